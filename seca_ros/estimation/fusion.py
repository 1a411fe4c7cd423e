"""Fused clutch-torque estimator of SECA_MODEL.md §7 (beyond the paper): normal force
from position, clutch torque and μ from the plate balance, the kiss point learned from
the load estimate's rise. Neither μ nor the kiss point has to be known.

Per sample, from the measured motor angle θm and the load estimate τ̂L of the fused
estimator's own RISE observer (friction with memory, so no standstill bias reaches T̂c):

    θ̂a = θm/Ng − Ng τ̂L/ka                     link compliance (4), Ta = Ng τL
    x̂p = β θ̂a                                 plate travel (8)
    F̂n = kp max(0, x̂p − x̂kiss)               pack (9), or a force-over-travel table
    T̂c = β F̂n − Ng τ̂L + T̂fa                  plate balance (10) without Ja ω̇a
    μ̂  = T̂c / (Rc F̂n)                        where F̂n ≥ fusion.mu_min_force

T̂fa is the nominal plate LuGre (5): its bristle state driven by the low-passed ωm/Ng,
its viscous term by that less the link's twist rate Ng τ̂̇L/ka. It is what the link
carries in free motion, so the free-motion load level is T̂fa/Ng.

Contact gate. The residual r = τ̂L − T̂fa/Ng − b (b: slow mean of the residual in forward
sliding with the clutch open, i.e. what the friction model misses) is noise around 0 in
free motion and rises linearly with travel once the disks touch:
Ta = ξ(μ) kp (xp − xkiss) + Tfa. The gate opens when r, low-passed over gate_samples
samples, exceeds gate_sigma standard deviations of its noise (estimated from r's fast
part, so a slow rise cannot raise the threshold; never below half the RISE chatter step
K1 Ts J̄m), in forward sliding past the first free_tau_s of each slide (the breakaway).
b and the noise are learned there only (free_tau_s of it before the first opening) and
carried from slide to slide: at rest τ̂L wanders inside the motor's static band (§8), so
the level at rest is no free level of the next approach. It closes
when r falls below half the threshold for gate_samples samples. While it is closed,
T̂c = F̂n = 0. After a start or a gap reset, once the restarted observer has converged
(free_tau_s), a plate past the kiss point by half the fit travel opens the gate on
position, without a fit: the run began, or went on, inside an engagement.

Touch-point learning. From the opening sample, the pairs (x̂p, r) over the next
fusion.fit_travel of plate travel are fitted by least squares (running sums, no
buffer): r = s (x̂p − x̂kiss) ⇒ x̂kiss = −c/s for the line r = s x̂p + c, i.e. the rise
extrapolated back to the free-motion level. The slope s = ξ(μ) kp/Ng is neither needed
nor assumed, only checked against the range the configured μ and pack allow. The
first good fit is taken; later ones move x̂kiss when within fusion.kiss_jump of it, or
when two in a row agree with each other (one bad engagement cannot move it). A gap
reset during the fit discards it.

The kernel is numba-compiled and called by the same bank step live and offline.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from seca_ros.params import SecaParams

# Configuration vector.
(FG_BETA, FG_NG, FG_KA, FG_RC, FG_FCA, FG_FSA, FG_WAS, FG_S0A, FG_S2A, FG_SIGMA, FG_FLOOR,
 FG_NGATE, FG_FREE_TAU, FG_WA_TAU, FG_FIT_TRAVEL, FG_FIT_MIN, FG_JUMP, FG_MU_MIN_F,
 FG_SLOPE_MIN, FG_SLOPE_MAX, FG_KISS0, FG_Q, FG_NHOLD) = range(23)
FG_SIZE = 23

# State vector.
(F_KISS, F_LEARNED, F_PENDING, F_HAS_PENDING, F_B, F_VAR, F_NFREE, F_GATE, F_NABOVE,
 F_NBELOW, F_WA, F_ZA, F_FIT, F_X0, F_SX, F_SY, F_SXX, F_SXY, F_N, F_ENG, F_THR,
 F_ACCEPTED, F_REJECTED, F_LAST_KISS_FIT, F_YF, F_TAU_PREV, F_TWIST, F_SLOPE,
 F_RESTARTED, F_VAR_SAVED, F_WAS_OPEN, F_SLIDE_N,
 # hold mode (SECA_MODEL.md §8): encoder anchor, samples without a certain motion, the
 # hold flag, μ's least-squares sums over the slip, the plate friction held
 F_ANCHOR, F_HAS_ANCHOR, F_STILL_N, F_HOLD, F_MU_STF, F_MU_SFF, F_MU_N,
 F_TFA_HOLD) = range(40)
# For σ (estimation/uncertainty.py): Σy² of the touch-point fit, and the 1σ spread of
# the kiss point in force [m].
F_SYY, F_KISS_SD = 40, 41
# Samples of settled forward sliding the free level and noise were learned from.
F_NLEVEL = 42
# Σ T̂c² of μ's least squares over the slip (σ of the held μ̂, uncertainty.py).
F_MU_STT = 43
F_SIZE = 44

# Outputs written by fusion_step: T̂c, F̂n, μ̂, x̂kiss, gate, fit event, then the fused
# load τ̂L (in a hold the one implied by position, else the observer's) and the hold flag.
U_TC, U_FN, U_MU, U_KISS, U_GATE, U_EVENT, U_LOAD, U_HOLD = range(8)
U_SIZE = 8
# Event codes (U_EVENT): a fit ended this sample.
EV_NONE, EV_KISS_ACCEPTED, EV_KISS_PENDING, EV_FIT_REJECTED = 0, 1, 2, 3


def pack_fusion(params: SecaParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(configuration vector, pack travel table [m], pack force table [N]).

    The linear pack is the two-point table (0, 0), (1 mm, kp · 1 mm), extrapolated.
    """
    pl, fu, ob = params.plant, params.fusion, params.observer
    if fu.pack_model == "table":
        px = np.array(fu.pack_travel, dtype=np.float64)
        pf = np.array(fu.pack_force, dtype=np.float64)
    else:
        px = np.array([0.0, 1.0e-3])
        pf = np.array([0.0, pl.kp * 1.0e-3])
    # Pack stiffness over the first 2 fit_travel of the table (linear: kp): the range of
    # slopes a touch-point fit may have. The fit itself is a straight line, so with a
    # progressive table it lands late by a fraction of the fit travel (README: limits).
    seg = np.diff(pf) / np.diff(px)
    near = px[:-1] < px[0] + 2.0 * fu.fit_travel
    k_lo, k_hi = float(seg[near].min()), float(seg[near].max())
    g = np.zeros(FG_SIZE)
    g[FG_BETA], g[FG_NG], g[FG_KA], g[FG_RC] = pl.beta, pl.Ng, pl.ka, pl.Rc
    g[FG_FCA], g[FG_FSA], g[FG_WAS] = pl.fca, pl.fsa, pl.omega_as
    g[FG_S0A], g[FG_S2A] = pl.sigma0a, pl.sigma2a
    g[FG_SIGMA] = fu.gate_sigma
    # The sign term of (27) steps d̂ by K1 Ts a sample: the load estimate's noise is
    # never below half that step, whatever the data say.
    g[FG_FLOOR] = 0.5 * ob.rise_k1 * params.sensor.sample_period * pl.J_bar
    g[FG_NGATE] = fu.gate_samples
    g[FG_FREE_TAU], g[FG_WA_TAU] = fu.free_tau_s, fu.plate_speed_tau_s
    g[FG_FIT_TRAVEL], g[FG_FIT_MIN], g[FG_JUMP] = fu.fit_travel, fu.fit_min_samples, fu.kiss_jump
    g[FG_MU_MIN_F] = fu.mu_min_force
    # Slope of the load rise over travel, s = ξ(μ) k / Ng, over the configured μ range,
    # with a factor 2 either way for the pack stiffness (a fit outside is not a contact).
    g[FG_SLOPE_MIN] = 0.5 * pl.xi(pl.mu_max) * max(k_lo, 1e-9) / pl.Ng
    g[FG_SLOPE_MAX] = 2.0 * pl.xi(pl.mu_min) * k_hi / pl.Ng
    g[FG_KISS0] = pl.x_kiss
    # Hold detection (SECA_MODEL.md §8). One count q is the quantizer's dither: a count
    # that ticks may be a move of any size across a boundary, two in one direction are a
    # move of at least q (five motor bristle lengths fsm/σ0m). The motor is at standstill
    # once no such move showed for the time one at its Stribeck speed ωms would take:
    # slower, its friction sits in the static band that §8 says no observer resolves.
    q = 2.0 * math.pi / params.sensor.encoder_counts
    g[FG_Q] = q
    g[FG_NHOLD] = max(1.0, math.ceil(2.0 * q / (pl.omega_ms * params.sensor.sample_period)))
    return g, px, pf


def initial_state(g: np.ndarray, kiss: float | None = None) -> np.ndarray:
    """Fresh state; ``kiss`` a learned kiss point to start from (else the configured)."""
    s = np.zeros(F_SIZE)
    s[F_KISS] = g[FG_KISS0] if kiss is None else kiss
    s[F_LEARNED] = 0.0 if kiss is None else 1.0
    s[F_VAR] = g[FG_FLOOR] ** 2
    s[F_VAR_SAVED] = s[F_VAR]
    # Before any fit the kiss point in force (configured, or from a state file) is
    # trusted to the distance a learned one may move unconfirmed.
    s[F_KISS_SD] = g[FG_JUMP]
    # A start is a restart: the run may begin with the clutch already engaged.
    s[F_RESTARTED] = 1.0
    return s


@njit(cache=True)
def pack_force(pen: float, px: np.ndarray, pf: np.ndarray) -> float:
    """Pack force [N] at penetration ``pen`` [m]: the table, linear beyond its ends."""
    if pen <= 0.0:
        return 0.0
    n = len(px)
    if pen >= px[n - 1]:
        k = (pf[n - 1] - pf[n - 2]) / (px[n - 1] - px[n - 2])
        return pf[n - 1] + k * (pen - px[n - 1])
    if pen < px[0]:        # a table starting past 0: no force before its first point
        return 0.0
    i = 1
    while px[i] < pen:
        i += 1
    w = (pen - px[i - 1]) / (px[i] - px[i - 1])
    return pf[i - 1] + w * (pf[i] - pf[i - 1])


@njit(cache=True)
def hold_force(x0: float, c: float, px: np.ndarray, pf: np.ndarray) -> float:
    """Normal force [N] in a hold (SECA_MODEL.md §8): the root of F = pack(x0 − c F), with
    x0 = β θm/Ng − β T̂fa/ka − x̂kiss the penetration the link would allow untwisted and
    c = β ξ(μ)/ka the travel the link's twist under Ta = ξ(μ) F + T̂fa takes back a newton.
    Exact on each segment of the (piecewise linear, non-decreasing) pack: on segment i,
    F = (pf_i + k_i (x0 − px_i)) / (1 + k_i c); the one whose penetration lies in it."""
    if x0 <= 0.0 or x0 < px[0]:
        return 0.0
    n = len(px)
    for i in range(n - 1):
        k = (pf[i + 1] - pf[i]) / (px[i + 1] - px[i])
        f = (pf[i] + k * (x0 - px[i])) / (1.0 + k * c)
        pen = x0 - c * f
        if pen <= px[i + 1] or i == n - 2:
            return f if f > 0.0 else 0.0
    return 0.0


@njit(cache=True)
def reset_dynamics(s: np.ndarray) -> None:
    """After a gap: the observer restarts, so the gate, the fit and the free level do
    too; what was learned (kiss point, engagements, the noise level) and the plate's
    friction memory are kept."""
    s[F_WAS_OPEN] = s[F_GATE]
    s[F_VAR_SAVED] = s[F_VAR]
    s[F_B] = 0.0
    s[F_NLEVEL] = 0.0
    s[F_NFREE] = 0.0
    s[F_GATE] = 0.0
    s[F_NBELOW] = 0.0
    # the plate's speed estimate and bristle state are kept: a clutch held through the
    # gap still holds the same friction (zero would be a guess of 0 N m, up to ±fsa off)
    s[F_TWIST] = 0.0
    s[F_FIT] = 0.0
    s[F_YF] = 0.0
    s[F_SLIDE_N] = 0.0
    s[F_RESTARTED] = 1.0
    # the count may have moved in the gap: standstill is judged anew; μ of the slip and
    # the plate friction held are what the clutch still has
    s[F_HAS_ANCHOR] = 0.0
    s[F_STILL_N] = 0.0
    s[F_HOLD] = 0.0


@njit(cache=True)
def _forget_mu(s: np.ndarray) -> None:
    """A new engagement: μ is learned from its own slip."""
    s[F_MU_STF] = 0.0
    s[F_MU_SFF] = 0.0
    s[F_MU_STT] = 0.0
    s[F_MU_N] = 0.0


@njit(cache=True)
def _threshold(s: np.ndarray, g: np.ndarray) -> float:
    """gate_sigma standard deviations of the low-passed residual's noise. F_VAR is the
    variance of the residual's fast part y − ȳ; for white noise through the first-order
    filter ȳ += a (y − ȳ), a = 1/gate_samples: var ȳ = var(y − ȳ) · a / (2 (1 − a))."""
    a = 1.0 / g[FG_NGATE]
    var = s[F_VAR] * (a / (2.0 * (1.0 - a))) if a < 1.0 else s[F_VAR]
    return g[FG_SIGMA] * max(math.sqrt(var), g[FG_FLOOR])


@njit(cache=True)
def kiss_spread(s: np.ndarray, slope: float, icpt: float, det: float) -> float:
    """1σ of the fitted kiss point x̂kiss = x0 − c/s [m] from the least-squares sums.

    Residual variance σr² = (Σy² − c Σy − s Σxy)/(n − 2); var c = σr² Σx²/det,
    var s = σr² n/det, cov(c, s) = −σr² Σx/det (det = n Σx² − (Σx)²); first order:
    var x̂kiss = var c/s² + c² var s/s⁴ − 2 c cov(c, s)/s³.
    """
    n = s[F_N]
    if n <= 2.0:
        return 0.0
    ssr = max(s[F_SYY] - icpt * s[F_SY] - slope * s[F_SXY], 0.0)
    vr = ssr / (n - 2.0)
    var_c = vr * s[F_SXX] / det
    var_s = vr * n / det
    cov = -vr * s[F_SX] / det
    var = var_c / slope**2 + icpt**2 * var_s / slope**4 - 2.0 * icpt * cov / slope**3
    return math.sqrt(max(var, 0.0))


@njit(cache=True)
def _finish_fit(s: np.ndarray, g: np.ndarray) -> int:
    """Kiss point from the running least-squares sums; returns the event code."""
    s[F_FIT] = 0.0
    n = s[F_N]
    det = n * s[F_SXX] - s[F_SX] * s[F_SX]
    if n < g[FG_FIT_MIN] or det <= 0.0:
        s[F_REJECTED] += 1.0
        return EV_FIT_REJECTED
    slope = (n * s[F_SXY] - s[F_SX] * s[F_SY]) / det
    s[F_SLOPE] = slope
    if not (g[FG_SLOPE_MIN] <= slope <= g[FG_SLOPE_MAX]):
        s[F_REJECTED] += 1.0
        return EV_FIT_REJECTED
    icpt = (s[F_SY] - slope * s[F_SX]) / n
    kiss = s[F_X0] - icpt / slope          # x was centred on the opening point
    s[F_LAST_KISS_FIT] = kiss
    sd = kiss_spread(s, slope, icpt, det)
    if s[F_LEARNED] == 0.0 or abs(kiss - s[F_KISS]) <= g[FG_JUMP] or (
            s[F_HAS_PENDING] != 0.0 and abs(kiss - s[F_PENDING]) <= g[FG_JUMP]):
        s[F_KISS] = kiss
        s[F_KISS_SD] = sd
        s[F_LEARNED] = 1.0
        s[F_HAS_PENDING] = 0.0
        s[F_ACCEPTED] += 1.0
        return EV_KISS_ACCEPTED
    s[F_PENDING] = kiss
    s[F_HAS_PENDING] = 1.0
    return EV_KISS_PENDING


@njit(cache=True)
def fusion_step(s: np.ndarray, g: np.ndarray, px: np.ndarray, pf: np.ndarray, dt: float,
                theta: float, x2: float, tau: float, out: np.ndarray) -> None:
    """One accepted sample: θm [rad], ωm [rad/s], τ̂L [N m] of the fused observer."""
    ng = g[FG_NG]
    # Plate speed ω̂a: ωm/Ng low-passed (the link twist rate and the quantization of ωm
    # would otherwise make the plate friction flip sign sample by sample).
    if dt > 0.0:
        a = dt / (g[FG_WA_TAU] + dt)
        s[F_WA] += a * (x2 / ng - s[F_WA])
    wa = s[F_WA]
    # The plate is slower than ωm/Ng by the twist rate of the link, Ng τ̇L/ka (≈ 40 %
    # during engagement): it enters the viscous term, low-passed alike. The bristle
    # state keeps ωm/Ng, whose sign is robust at rest.
    if dt > 0.0:
        rate = ng * (tau - s[F_TAU_PREV]) / (g[FG_KA] * dt)
        s[F_TWIST] += a * (rate - s[F_TWIST])
    s[F_TAU_PREV] = tau
    # Plate LuGre (5) with memory: exact bristle step for frozen ω̂a (as the plant does).
    sliding = False
    if dt > 0.0 and wa != 0.0:
        r2 = (wa / g[FG_WAS]) ** 2
        # Past the Stribeck speed the exponential is below the rounding of fca.
        strib = (g[FG_FSA] - g[FG_FCA]) * math.exp(-r2) if r2 < 60.0 else 0.0
        ga = (g[FG_FCA] + strib) / g[FG_S0A]
        zss = ga if wa > 0.0 else -ga
        s[F_ZA] = zss + (s[F_ZA] - zss) * math.exp(-abs(wa) * dt / ga)
        # forward sliding: the bristles near their steady deflection, the model's free
        # level known (in presliding the true friction flips faster or slower than the
        # model, and that transient is no contact)
        sliding = wa > 0.0 and s[F_ZA] >= 0.9 * ga
    tfa = g[FG_S0A] * s[F_ZA] + g[FG_S2A] * (wa - s[F_TWIST])
    # Plate travel from position through the link compliance (4), (8).
    xp = g[FG_BETA] * (theta / ng - ng * tau / g[FG_KA])
    resid = tau - tfa / ng
    event = EV_NONE
    y = resid - s[F_B]
    # The gate looks at the residual low-passed over gate_samples samples: RISE's
    # chatter and the speed quantization are white-ish, a contact is a steady rise.
    if dt > 0.0:
        s[F_YF] += (y - s[F_YF]) / g[FG_NGATE]
    else:
        s[F_YF] = 0.0
    yf = s[F_YF]
    if s[F_GATE] == 0.0:
        # Clutch open: track the free-motion level and the noise of the low-passed
        # residual, from inliers only (a rise must not be learned as the free level).
        n_free = g[FG_FREE_TAU] / dt if dt > 0.0 else 1.0
        s[F_NFREE] += 1.0
        thr = _threshold(s, g)
        s[F_THR] = thr
        warm = dt > 0.0 and s[F_NFREE] >= n_free
        if warm and s[F_RESTARTED] != 0.0:
            # First warm sample after a start or a gap reset (the restarted observer has
            # converged): if the position says the disks are pressed (past the kiss point
            # by half the fit travel), an engagement is in progress. The level learned
            # while warming up is the engaged load, not the free one: fall back on the
            # friction model's free level and the noise known before, open without a fit.
            s[F_RESTARTED] = 0.0
            if xp - s[F_KISS] > 0.5 * g[FG_FIT_TRAVEL]:
                s[F_B] = 0.0
                s[F_NLEVEL] = 0.0
                s[F_VAR] = s[F_VAR_SAVED]
                s[F_THR] = _threshold(s, g)
                s[F_YF] = resid
                s[F_GATE] = 1.0
                s[F_NBELOW] = 0.0
                s[F_FIT] = 0.0
                if s[F_WAS_OPEN] == 0.0:      # not the engagement the gap interrupted
                    s[F_ENG] += 1.0
                    _forget_mu(s)
        # The level and noise the gate compares with are those of forward sliding, the
        # only motion in which it opens, learned only there and carried from one slide
        # to the next. At rest the motor's friction carries an unknown part of the load
        # (its static band ±fsm, SECA_MODEL.md §8): the observer's τ̂L wanders inside it
        # the longer the motor stands (0.02 N m after a few seconds, several thresholds),
        # so a level learned at rest or in reverse is no free level of the next slide.
        # Each slide's first free_tau_s (the breakaway: the bristles of model and plant
        # flip at slightly different instants) is neither learned nor gated.
        s[F_SLIDE_N] = s[F_SLIDE_N] + 1.0 if sliding else 0.0
        settled = warm and s[F_SLIDE_N] >= n_free
        known = s[F_NLEVEL] >= n_free
        if s[F_GATE] == 0.0 and settled and (not known or yf < 0.5 * thr):
            # Until the level is known everything is learned (a running mean); then a
            # drop below it is, a rise is not. The noise sees at most the threshold, so
            # one step of the level does not blind the gate for long; it comes from the
            # residual's fast part: a slow rise or drift of the level must not raise the
            # threshold (it would outrun any contact).
            s[F_NLEVEL] += 1.0
            w = 1.0 / min(s[F_NLEVEL], max(n_free, 1.0))
            hf = y - yf
            s[F_B] += w * y
            s[F_VAR] += w * (min(hf * hf, thr * thr) - s[F_VAR])
        if s[F_GATE] == 0.0 and settled and known and yf > thr:
            s[F_GATE] = 1.0
            s[F_NBELOW] = 0.0
            s[F_ENG] += 1.0
            # Fit from here, against the free level frozen now.
            s[F_FIT] = 1.0
            s[F_X0] = xp
            s[F_SX] = 0.0
            s[F_SY] = 0.0
            s[F_SXX] = 0.0
            s[F_SXY] = 0.0
            s[F_SYY] = 0.0
            s[F_N] = 0.0
            _forget_mu(s)
    if s[F_GATE] != 0.0:
        if s[F_FIT] != 0.0:
            # Centre x on the opening point: the sums stay well conditioned.
            xc = xp - s[F_X0]
            s[F_SX] += xc
            s[F_SY] += y
            s[F_SXX] += xc * xc
            s[F_SXY] += xc * y
            s[F_SYY] += y * y
            s[F_N] += 1.0
            if xc >= g[FG_FIT_TRAVEL]:
                event = _finish_fit(s, g)
        if yf < 0.5 * s[F_THR]:
            s[F_NBELOW] += 1.0
        else:
            s[F_NBELOW] = 0.0
        if s[F_NBELOW] >= g[FG_NGATE]:
            # Clutch open again. A fit the plate travel did not complete (a short
            # engagement) is still used if it covered half the travel.
            if s[F_FIT] != 0.0 and s[F_SX] / max(s[F_N], 1.0) >= 0.25 * g[FG_FIT_TRAVEL]:
                event = _finish_fit(s, g)
            s[F_GATE] = 0.0
            s[F_FIT] = 0.0
    # Standstill (SECA_MODEL.md §8): no move of two counts from the anchor for FG_NHOLD
    # samples. A move ends a hold at once.
    count = math.floor(theta / g[FG_Q] + 0.5)
    if s[F_HAS_ANCHOR] == 0.0 or abs(count - s[F_ANCHOR]) >= 2.0:
        s[F_ANCHOR] = count
        s[F_HAS_ANCHOR] = 1.0
        s[F_STILL_N] = 0.0
        s[F_HOLD] = 0.0
    elif dt > 0.0:
        s[F_STILL_N] += 1.0
    still = s[F_STILL_N] >= g[FG_NHOLD]
    mu_known = s[F_MU_N] >= g[FG_FIT_MIN] and s[F_MU_SFF] > 0.0
    out[U_LOAD] = tau
    out[U_HOLD] = 0.0
    if s[F_GATE] != 0.0 and still and mu_known:
        if s[F_HOLD] == 0.0:
            # the plate stopped with the friction it had: its bristles keep it
            s[F_HOLD] = 1.0
            s[F_TFA_HOLD] = tfa
        # μ from the last slip, F̂n from position (§8): τ̂L is unknown within the motor's
        # static band here, and a count ticking must not move the estimate.
        mu = s[F_MU_STF] / (g[FG_RC] * s[F_MU_SFF])
        beta = g[FG_BETA]
        xi = beta - mu * g[FG_RC]
        x0 = beta * theta / ng - beta * s[F_TFA_HOLD] / g[FG_KA] - s[F_KISS]
        fn = hold_force(x0, beta * xi / g[FG_KA], px, pf)
        out[U_TC] = mu * g[FG_RC] * fn
        out[U_FN] = fn
        out[U_MU] = mu
        out[U_LOAD] = (xi * fn + s[F_TFA_HOLD]) / ng
        out[U_HOLD] = 1.0
    elif s[F_GATE] != 0.0:
        s[F_HOLD] = 0.0
        fn = pack_force(xp - s[F_KISS], px, pf)
        tc = g[FG_BETA] * fn - ng * tau + tfa
        if tc < 0.0:
            tc = 0.0
        out[U_TC] = tc
        out[U_FN] = fn
        out[U_MU] = tc / (g[FG_RC] * fn) if fn >= g[FG_MU_MIN_F] else np.nan
        if s[F_FIT] == 0.0 and sliding and not still and fn >= g[FG_MU_MIN_F]:
            # μ of this slip: least squares of T̂c = μ Rc F̂n (constant noise on T̂c),
            # once the kiss point of this engagement is settled, forgetting with the
            # time constant free_tau_s: a hold keeps the μ the clutch had as it locked,
            # not the slip's mean (the slip heats it: on endurance μ falls by up to
            # 0.0075 within one slip). free_tau_s/Ts samples (100) keep μ̂'s noise from
            # T̂c's per-sample noise (570 σ(τ̂L) ≈ 2.5 N m) near 0.25 N m of T̂c.
            lam = math.exp(-dt / g[FG_FREE_TAU])
            s[F_MU_STF] = lam * s[F_MU_STF] + tc * fn
            s[F_MU_SFF] = lam * s[F_MU_SFF] + fn * fn
            s[F_MU_STT] = lam * s[F_MU_STT] + tc * tc
            s[F_MU_N] = lam * s[F_MU_N] + 1.0
    else:
        s[F_HOLD] = 0.0
        out[U_TC] = 0.0
        out[U_FN] = 0.0
        out[U_MU] = np.nan
    out[U_KISS] = s[F_KISS]
    out[U_GATE] = s[F_GATE]
    out[U_EVENT] = event
