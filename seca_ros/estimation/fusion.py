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

from seca_ros.estimation.records import new_record
from seca_ros.params import SecaParams
from seca_ros.physics import lugre, wedge
from seca_ros.physics.lugre import LuGre
from seca_ros.physics.wedge import hold_force, pack_force

f8 = np.float64
# Configuration (pack_fusion).
FUSION_CONFIG = np.dtype([
    ("beta", f8),          # β = 2 rp tan α [m/rad] (8)
    ("ng", f8),            # gear ratio Ng
    ("ka", f8),            # link stiffness [N m/rad] (4)
    ("rc", f8),            # mean friction radius Rc [m]
    ("fca", f8),           # plate LuGre (5): Coulomb level [N m]
    ("fsa", f8),           # static level [N m]
    ("omega_as", f8),      # Stribeck speed [rad/s]
    ("sigma0a", f8),       # bristle stiffness [N m/rad]
    ("sigma2a", f8),       # viscous coefficient [N m s/rad]
    ("gate_sigma", f8),    # gate threshold [standard deviations]
    ("floor", f8),         # least noise of τ̂L, half the RISE step K1 Ts J̄m [N m]
    ("gate_samples", f8),  # gate low-pass and closing count [samples]
    ("free_tau", f8),      # free level learning time [s]
    ("omega_a_tau", f8),   # plate speed low-pass [s]
    ("fit_travel", f8),    # touch-point fit travel [m]
    ("fit_min", f8),       # least samples of a fit
    ("kiss_jump", f8),     # largest unconfirmed move of x̂kiss [m]
    ("mu_min_force", f8),  # least F̂n for μ̂ [N]
    ("slope_min", f8),     # range of the fitted rise s = ξ(μ) k/Ng [N m/m]
    ("slope_max", f8),
    ("kiss0", f8),         # configured kiss point [m]
    ("count", f8),         # one encoder count [rad]
    ("n_hold", f8),        # samples without a move that make a standstill
])

# State (initial_state).
FUSED_STATE = np.dtype([
    ("kiss", f8),           # x̂kiss [m of plate travel]
    ("learned", f8),        # 1 once a kiss point was learned (or loaded)
    ("pending", f8),        # a fit far from x̂kiss, waiting for a second to agree [m]
    ("has_pending", f8),
    ("level", f8),          # b: the free-motion level of the residual [N m]
    ("var", f8),            # variance of the residual's fast part [N² m²]
    ("n_free", f8),         # samples since the (re)start
    ("gate", f8),           # 1 while the contact gate is open
    ("n_below", f8),        # samples below half the threshold, gate open
    ("omega_a", f8),        # ω̂a: ωm/Ng low-passed [rad/s]
    ("z_a", f8),            # plate bristle deflection [rad]
    ("fitting", f8),        # 1 while a touch-point fit runs
    ("x0", f8),             # x̂p where the fit began [m]
    ("sx", f8),             # least-squares sums of the fit: Σx, Σy, Σx², Σxy, n
    ("sy", f8),
    ("sxx", f8),
    ("sxy", f8),
    ("n_fit", f8),
    ("engagements", f8),    # contact-gate openings
    ("threshold", f8),      # the gate threshold in force [N m]
    ("accepted", f8),       # touch-point fits accepted, rejected
    ("rejected", f8),
    ("last_kiss_fit", f8),  # the last fit's kiss point [m]
    ("resid_lp", f8),       # the residual low-passed over gate_samples [N m]
    ("tau_prev", f8),       # τ̂L of the last sample [N m]
    ("twist_rate", f8),     # the link's twist rate Ng τ̂̇L/ka, low-passed [rad/s]
    ("slope", f8),          # the last fit's slope [N m/m]
    ("restarted", f8),      # 1 after a start or gap reset, until warm
    ("var_saved", f8),      # var before the gap reset
    ("was_open", f8),       # the gate before the gap reset
    ("n_slide", f8),        # samples of this forward slide
    ("anchor", f8),         # hold mode (§8): the encoder count moves are measured from
    ("has_anchor", f8),
    ("n_still", f8),        # samples without a move of two counts
    ("hold", f8),           # 1 in a hold
    ("mu_stf", f8),         # μ's least-squares sums over the slip: Σ T̂c F̂n, Σ F̂n², n
    ("mu_sff", f8),
    ("mu_n", f8),
    ("tfa_hold", f8),       # the plate friction held [N m]
    ("syy", f8),            # Σy² of the fit (for σ)
    ("kiss_sd", f8),        # 1σ of x̂kiss in force [m] (for σ)
    ("n_level", f8),        # samples of settled forward sliding the level was learned from
    ("mu_stt", f8),         # Σ T̂c² of μ's least squares (for σ of the held μ̂)
])

# Outputs written by fusion_step: T̂c, F̂n, μ̂, x̂kiss, gate, fit event, then the fused
# load τ̂L (in a hold the one implied by position, else the observer's) and the hold flag.
U_TC, U_FN, U_MU, U_KISS, U_GATE, U_EVENT, U_LOAD, U_HOLD = range(8)
U_SIZE = 8
# Event codes (U_EVENT): a fit ended this sample.
EV_NONE, EV_KISS_ACCEPTED, EV_KISS_PENDING, EV_FIT_REJECTED = 0, 1, 2, 3


def pack_fusion(params: SecaParams) -> tuple[np.void, np.ndarray, np.ndarray]:
    """(configuration record, pack travel table [m], pack force table [N]).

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
    g = new_record(FUSION_CONFIG)
    g["beta"], g["ng"], g["ka"], g["rc"] = pl.beta, pl.Ng, pl.ka, pl.Rc
    g["fca"], g["fsa"], g["omega_as"] = pl.fca, pl.fsa, pl.omega_as
    g["sigma0a"], g["sigma2a"] = pl.sigma0a, pl.sigma2a
    g["gate_sigma"] = fu.gate_sigma
    # The sign term of (27) steps d̂ by K1 Ts a sample: the load estimate's noise is
    # never below half that step, whatever the data say.
    g["floor"] = 0.5 * ob.rise_k1 * params.sensor.sample_period * pl.J_bar
    g["gate_samples"] = fu.gate_samples
    g["free_tau"], g["omega_a_tau"] = fu.free_tau_s, fu.plate_speed_tau_s
    g["fit_travel"], g["fit_min"], g["kiss_jump"] = fu.fit_travel, fu.fit_min_samples, fu.kiss_jump
    g["mu_min_force"] = fu.mu_min_force
    # Slope of the load rise over travel, s = ξ(μ) k / Ng, over the configured μ range,
    # with a factor 2 either way for the pack stiffness (a fit outside is not a contact).
    g["slope_min"] = 0.5 * pl.xi(pl.mu_max) * max(k_lo, 1e-9) / pl.Ng
    g["slope_max"] = 2.0 * pl.xi(pl.mu_min) * k_hi / pl.Ng
    g["kiss0"] = pl.x_kiss
    # Hold detection (SECA_MODEL.md §8). One count q is the quantizer's dither: a count
    # that ticks may be a move of any size across a boundary, two in one direction are a
    # move of at least q (five motor bristle lengths fsm/σ0m). The motor is at standstill
    # once no such move showed for the time one at its Stribeck speed ωms would take:
    # slower, its friction sits in the static band that §8 says no observer resolves.
    q = 2.0 * math.pi / params.sensor.encoder_counts
    g["count"] = q
    g["n_hold"] = max(1.0, math.ceil(2.0 * q / (pl.omega_ms * params.sensor.sample_period)))
    return g, px, pf


def initial_state(g: np.void, kiss: float | None = None) -> np.void:
    """Fresh state; ``kiss`` a learned kiss point to start from (else the configured)."""
    s = new_record(FUSED_STATE)
    s["kiss"] = g["kiss0"] if kiss is None else kiss
    s["learned"] = 0.0 if kiss is None else 1.0
    s["var"] = g["floor"] ** 2
    s["var_saved"] = s["var"]
    # Before any fit the kiss point in force (configured, or from a state file) is
    # trusted to the distance a learned one may move unconfirmed.
    s["kiss_sd"] = g["kiss_jump"]
    # A start is a restart: the run may begin with the clutch already engaged.
    s["restarted"] = 1.0
    return s


@njit(cache=True)
def plate_lugre(g: np.void) -> LuGre:
    """The nominal plate LuGre (5). σ1 = 0: the σ1 ż term, formed from a low-passed
    quantized speed, would only inject noise."""
    return LuGre(g.fca, g.fsa, g.omega_as, g.sigma0a, 0.0, g.sigma2a)


@njit(cache=True)
def reset_dynamics(s: np.void) -> None:
    """After a gap: the observer restarts, so the gate, the fit and the free level do
    too; what was learned (kiss point, engagements, the noise level) and the plate's
    friction memory are kept."""
    s.was_open = s.gate
    s.var_saved = s.var
    s.level = 0.0
    s.n_level = 0.0
    s.n_free = 0.0
    s.gate = 0.0
    s.n_below = 0.0
    # the plate's speed estimate and bristle state are kept: a clutch held through the
    # gap still holds the same friction (zero would be a guess of 0 N m, up to ±fsa off)
    s.twist_rate = 0.0
    s.fitting = 0.0
    s.resid_lp = 0.0
    s.n_slide = 0.0
    s.restarted = 1.0
    # the count may have moved in the gap: standstill is judged anew; μ of the slip and
    # the plate friction held are what the clutch still has
    s.has_anchor = 0.0
    s.n_still = 0.0
    s.hold = 0.0


@njit(cache=True)
def _forget_mu(s: np.void) -> None:
    """A new engagement: μ is learned from its own slip."""
    s.mu_stf = 0.0
    s.mu_sff = 0.0
    s.mu_stt = 0.0
    s.mu_n = 0.0


@njit(cache=True)
def _threshold(s: np.void, g: np.void) -> float:
    """gate_sigma standard deviations of the low-passed residual's noise. var is the
    variance of the residual's fast part y − ȳ; for white noise through the first-order
    filter ȳ += a (y − ȳ), a = 1/gate_samples: var ȳ = var(y − ȳ) · a / (2 (1 − a))."""
    a = 1.0 / g.gate_samples
    var = s.var * (a / (2.0 * (1.0 - a))) if a < 1.0 else s.var
    return g.gate_sigma * max(math.sqrt(var), g.floor)


@njit(cache=True)
def kiss_spread(s: np.void, slope: float, icpt: float, det: float) -> float:
    """1σ of the fitted kiss point x̂kiss = x0 − c/s [m] from the least-squares sums.

    Residual variance σr² = (Σy² − c Σy − s Σxy)/(n − 2); var c = σr² Σx²/det,
    var s = σr² n/det, cov(c, s) = −σr² Σx/det (det = n Σx² − (Σx)²); first order:
    var x̂kiss = var c/s² + c² var s/s⁴ − 2 c cov(c, s)/s³.
    """
    n = s.n_fit
    if n <= 2.0:
        return 0.0
    ssr = max(s.syy - icpt * s.sy - slope * s.sxy, 0.0)
    vr = ssr / (n - 2.0)
    var_c = vr * s.sxx / det
    var_s = vr * n / det
    cov = -vr * s.sx / det
    var = var_c / slope**2 + icpt**2 * var_s / slope**4 - 2.0 * icpt * cov / slope**3
    return math.sqrt(max(var, 0.0))


@njit(cache=True)
def _finish_fit(s: np.void, g: np.void) -> int:
    """Kiss point from the running least-squares sums; returns the event code."""
    s.fitting = 0.0
    n = s.n_fit
    det = n * s.sxx - s.sx * s.sx
    if n < g.fit_min or det <= 0.0:
        s.rejected += 1.0
        return EV_FIT_REJECTED
    slope = (n * s.sxy - s.sx * s.sy) / det
    s.slope = slope
    if not (g.slope_min <= slope <= g.slope_max):
        s.rejected += 1.0
        return EV_FIT_REJECTED
    icpt = (s.sy - slope * s.sx) / n
    kiss = s.x0 - icpt / slope          # x was centred on the opening point
    s.last_kiss_fit = kiss
    sd = kiss_spread(s, slope, icpt, det)
    if s.learned == 0.0 or abs(kiss - s.kiss) <= g.kiss_jump or (
            s.has_pending != 0.0 and abs(kiss - s.pending) <= g.kiss_jump):
        s.kiss = kiss
        s.kiss_sd = sd
        s.learned = 1.0
        s.has_pending = 0.0
        s.accepted += 1.0
        return EV_KISS_ACCEPTED
    s.pending = kiss
    s.has_pending = 1.0
    return EV_KISS_PENDING


@njit(cache=True)
def fusion_step(s: np.void, g: np.void, px: np.ndarray, pf: np.ndarray, dt: float,
                theta: float, x2: float, tau: float, out: np.ndarray) -> None:
    """One accepted sample: θm [rad], ωm [rad/s], τ̂L [N m] of the fused observer."""
    ng = g.ng
    # Plate speed ω̂a: ωm/Ng low-passed (the link twist rate and the quantization of ωm
    # would otherwise make the plate friction flip sign sample by sample).
    if dt > 0.0:
        a = dt / (g.omega_a_tau + dt)
        s.omega_a += a * (x2 / ng - s.omega_a)
    wa = s.omega_a
    # The plate is slower than ωm/Ng by the twist rate of the link, Ng τ̇L/ka (≈ 40 %
    # during engagement): it enters the viscous term, low-passed alike. The bristle
    # state keeps ωm/Ng, whose sign is robust at rest.
    if dt > 0.0:
        rate = ng * (tau - s.tau_prev) / (g.ka * dt)
        s.twist_rate += a * (rate - s.twist_rate)
    s.tau_prev = tau
    # Plate LuGre (5) with memory: exact bristle step for frozen ω̂a (as the plant does).
    sliding = False
    fr = plate_lugre(g)
    if dt > 0.0 and wa != 0.0:
        ga = lugre.g_of(wa, fr)
        s.z_a = lugre.bristle_step(s.z_a, wa, ga, dt)
        # forward sliding: the bristles near their steady deflection, the model's free
        # level known (in presliding the true friction flips faster or slower than the
        # model, and that transient is no contact)
        sliding = wa > 0.0 and s.z_a >= 0.9 * ga
    tfa = lugre.torque(s.z_a, 0.0, wa - s.twist_rate, fr)
    # Plate travel from position through the link compliance (4), (8).
    xp = wedge.plate_travel(theta, tau, g.beta, ng, g.ka)
    resid = tau - tfa / ng
    event = EV_NONE
    y = resid - s.level
    # The gate looks at the residual low-passed over gate_samples samples: RISE's
    # chatter and the speed quantization are white-ish, a contact is a steady rise.
    if dt > 0.0:
        s.resid_lp += (y - s.resid_lp) / g.gate_samples
    else:
        s.resid_lp = 0.0
    yf = s.resid_lp
    if s.gate == 0.0:
        # Clutch open: track the free-motion level and the noise of the low-passed
        # residual, from inliers only (a rise must not be learned as the free level).
        n_free = g.free_tau / dt if dt > 0.0 else 1.0
        s.n_free += 1.0
        thr = _threshold(s, g)
        s.threshold = thr
        warm = dt > 0.0 and s.n_free >= n_free
        if warm and s.restarted != 0.0:
            # First warm sample after a start or a gap reset (the restarted observer has
            # converged): if the position says the disks are pressed (past the kiss point
            # by half the fit travel), an engagement is in progress. The level learned
            # while warming up is the engaged load, not the free one: fall back on the
            # friction model's free level and the noise known before, open without a fit.
            s.restarted = 0.0
            if xp - s.kiss > 0.5 * g.fit_travel:
                s.level = 0.0
                s.n_level = 0.0
                s.var = s.var_saved
                s.threshold = _threshold(s, g)
                s.resid_lp = resid
                s.gate = 1.0
                s.n_below = 0.0
                s.fitting = 0.0
                if s.was_open == 0.0:      # not the engagement the gap interrupted
                    s.engagements += 1.0
                    _forget_mu(s)
        # The level and noise the gate compares with are those of forward sliding, the
        # only motion in which it opens, learned only there and carried from one slide
        # to the next. At rest the motor's friction carries an unknown part of the load
        # (its static band ±fsm, SECA_MODEL.md §8): the observer's τ̂L wanders inside it
        # the longer the motor stands (0.02 N m after a few seconds, several thresholds),
        # so a level learned at rest or in reverse is no free level of the next slide.
        # Each slide's first free_tau_s (the breakaway: the bristles of model and plant
        # flip at slightly different instants) is neither learned nor gated.
        s.n_slide = s.n_slide + 1.0 if sliding else 0.0
        settled = warm and s.n_slide >= n_free
        known = s.n_level >= n_free
        if s.gate == 0.0 and settled and (not known or yf < 0.5 * thr):
            # Until the level is known everything is learned (a running mean); then a
            # drop below it is, a rise is not. The noise sees at most the threshold, so
            # one step of the level does not blind the gate for long; it comes from the
            # residual's fast part: a slow rise or drift of the level must not raise the
            # threshold (it would outrun any contact).
            s.n_level += 1.0
            w = 1.0 / min(s.n_level, max(n_free, 1.0))
            hf = y - yf
            s.level += w * y
            s.var += w * (min(hf * hf, thr * thr) - s.var)
        if s.gate == 0.0 and settled and known and yf > thr:
            s.gate = 1.0
            s.n_below = 0.0
            s.engagements += 1.0
            # Fit from here, against the free level frozen now.
            s.fitting = 1.0
            s.x0 = xp
            s.sx = 0.0
            s.sy = 0.0
            s.sxx = 0.0
            s.sxy = 0.0
            s.syy = 0.0
            s.n_fit = 0.0
            _forget_mu(s)
    if s.gate != 0.0:
        if s.fitting != 0.0:
            # Centre x on the opening point: the sums stay well conditioned.
            xc = xp - s.x0
            s.sx += xc
            s.sy += y
            s.sxx += xc * xc
            s.sxy += xc * y
            s.syy += y * y
            s.n_fit += 1.0
            if xc >= g.fit_travel:
                event = _finish_fit(s, g)
        if yf < 0.5 * s.threshold:
            s.n_below += 1.0
        else:
            s.n_below = 0.0
        if s.n_below >= g.gate_samples:
            # Clutch open again. A fit the plate travel did not complete (a short
            # engagement) is still used if it covered half the travel.
            if s.fitting != 0.0 and s.sx / max(s.n_fit, 1.0) >= 0.25 * g.fit_travel:
                event = _finish_fit(s, g)
            s.gate = 0.0
            s.fitting = 0.0
    # Standstill (SECA_MODEL.md §8): no move of two counts from the anchor for n_hold
    # samples. A move ends a hold at once.
    count = math.floor(theta / g.count + 0.5)
    if s.has_anchor == 0.0 or abs(count - s.anchor) >= 2.0:
        s.anchor = count
        s.has_anchor = 1.0
        s.n_still = 0.0
        s.hold = 0.0
    elif dt > 0.0:
        s.n_still += 1.0
    still = s.n_still >= g.n_hold
    mu_known = s.mu_n >= g.fit_min and s.mu_sff > 0.0
    out[U_LOAD] = tau
    out[U_HOLD] = 0.0
    if s.gate != 0.0 and still and mu_known:
        if s.hold == 0.0:
            # the plate stopped with the friction it had: its bristles keep it
            s.hold = 1.0
            s.tfa_hold = tfa
        # μ from the last slip, F̂n from position (§8): τ̂L is unknown within the motor's
        # static band here, and a count ticking must not move the estimate.
        mu = s.mu_stf / (g.rc * s.mu_sff)
        beta = g.beta
        xi = beta - mu * g.rc
        x0 = beta * theta / ng - beta * s.tfa_hold / g.ka - s.kiss
        fn = hold_force(x0, beta * xi / g.ka, px, pf)
        out[U_TC] = mu * g.rc * fn
        out[U_FN] = fn
        out[U_MU] = mu
        out[U_LOAD] = (xi * fn + s.tfa_hold) / ng
        out[U_HOLD] = 1.0
    elif s.gate != 0.0:
        s.hold = 0.0
        fn = pack_force(xp - s.kiss, px, pf)
        tc = g.beta * fn - ng * tau + tfa
        if tc < 0.0:
            tc = 0.0
        out[U_TC] = tc
        out[U_FN] = fn
        out[U_MU] = tc / (g.rc * fn) if fn >= g.mu_min_force else np.nan
        if s.fitting == 0.0 and sliding and not still and fn >= g.mu_min_force:
            # μ of this slip: least squares of T̂c = μ Rc F̂n (constant noise on T̂c),
            # once the kiss point of this engagement is settled, forgetting with the
            # time constant free_tau_s: a hold keeps the μ the clutch had as it locked,
            # not the slip's mean (the slip heats it: on endurance μ falls by up to
            # 0.0075 within one slip). free_tau_s/Ts samples (100) keep μ̂'s noise from
            # T̂c's per-sample noise (570 σ(τ̂L) ≈ 2.5 N m) near 0.25 N m of T̂c.
            lam = math.exp(-dt / g.free_tau)
            s.mu_stf = lam * s.mu_stf + tc * fn
            s.mu_sff = lam * s.mu_sff + fn * fn
            s.mu_stt = lam * s.mu_stt + tc * tc
            s.mu_n = lam * s.mu_n + 1.0
    else:
        s.hold = 0.0
        out[U_TC] = 0.0
        out[U_FN] = 0.0
        out[U_MU] = np.nan
    out[U_KISS] = s.kiss
    out[U_GATE] = s.gate
    out[U_EVENT] = event
