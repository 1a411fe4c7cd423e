"""Both observers side by side, with input checks, gap handling and the clutch map.

This is the one estimator path of seca_ros: the live observer node calls
:meth:`EstimatorBank.update` per sample, ``seca simulate`` and ``seca analyze``
call :meth:`EstimatorBank.run_batch`, and both end in the same compiled
:func:`bank_step`. Intervals come from integer nanosecond stamps, so a live run
stamped t0 + k Ts sees exactly the dt of an offline run stamped k Ts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
from numba import njit

from seca_ros.estimation import uncertainty
from seca_ros.estimation.fusion import (
    FUSED_STATE,
    FUSION_CONFIG,
    U_EVENT,
    U_FN,
    U_GATE,
    U_HOLD,
    U_KISS,
    U_LOAD,
    U_MU,
    U_SIZE,
    U_TC,
    fusion_step,
    initial_state,
    pack_fusion,
    reset_dynamics,
)
from seca_ros.estimation.observers import (
    FRICTION_STATE,
    MODEL,
    PI_GAINS,
    PI_STATE,
    RISE_GAINS,
    RISE_STATE,
    PIObserver,
    RISEObserver,
    clutch_map,
    friction,
    lugre_friction,
    pack_model,
    pi_step,
    restart,
    rise_step,
)
from seca_ros.estimation.records import field_buffer, new_buffer, record
from seca_ros.estimation.uncertainty import (
    SIGMA_CONFIG,
    V_FN,
    V_SIZE,
    V_TC,
    sigma_step,
)
from seca_ros.params import ObserverParams, ParamError, SecaParams

f8 = np.float64
# What the bank itself needs: the gap that restarts the observers [s], the static map
# (12) per N m of τ̂L, and whether RISE and PI use the friction with memory (1) or (19).
BANK_GAINS = np.dtype([("gap", f8), ("fn_per_tau", f8), ("tc_per_tau", f8),
                       ("with_memory", f8)])
# The configuration of one compiled step: the bank's, the nominal model (18)-(19), the
# gains of RISE and PI (the paper's map), of the fused estimator's own RISE (always the
# printed-correct (24) and the friction with memory), the fusion's and σ's.
BANK_CONFIG = np.dtype([("bank", BANK_GAINS), ("model", MODEL), ("pi", PI_GAINS),
                        ("rise", RISE_GAINS), ("fused_rise", RISE_GAINS),
                        ("fusion", FUSION_CONFIG), ("sigma", SIGMA_CONFIG)])
# The stamp of the last accepted sample [ns] and whether there was one.
CLOCK = np.dtype([("last_ns", np.int64), ("started", np.int64)])
# Every estimator's state: the clock, RISE and PI with their shared friction memory, the
# fused estimator's RISE with its own, the fusion (σ has none of its own).
BANK_STATE = np.dtype([("clock", CLOCK), ("pi", PI_STATE), ("rise", RISE_STATE),
                       ("friction", FRICTION_STATE), ("fused_rise", RISE_STATE),
                       ("fused_friction", FRICTION_STATE), ("fused", FUSED_STATE)])
# Status of one sample.
OK, REJECT_NONFINITE, REJECT_ORDER, OK_AFTER_RESET = 0, 1, 2, 3
STATUS_REASONS = {REJECT_NONFINITE: "nonfinite", REJECT_ORDER: "out_of_order"}
# Output vector: τ̂L, T̂c, F̂n for RISE then PI (the paper's map (12)), then the fused
# estimator: its τ̂L, T̂c, F̂n, μ̂ (NaN where undefined), x̂kiss, gate, fit event, the
# fused load as published (in a hold: implied by position, SECA_MODEL.md §8), hold flag.
O_RISE_LOAD, O_RISE_TC, O_RISE_FN, O_PI_LOAD, O_PI_TC, O_PI_FN = range(6)
O_FU_LOAD = 6
O_FU = 7                     # fusion_step's outputs start here (U_* offsets)
O_SG = O_FU + U_SIZE         # then σ(T̂c), σ(F̂n) of uncertainty.sigma_step (V_* offsets)
N_OUT = O_SG + V_SIZE


@njit(cache=True)
def bank_step(st: np.void, cfg: np.void, px: np.ndarray, pf: np.ndarray, stamp_ns: int,
              theta: float, x2: float, u: float, out: np.ndarray) -> int:
    """One sample through all three estimators (``st``: a :data:`BANK_STATE` record,
    ``cfg``: a :data:`BANK_CONFIG` record, px/pf the pack table). Rejected samples leave
    every state as it was.

    RISE and PI see the same friction torque of the nominal model: the paper's static
    Tf(ω) (default), or the LuGre model with memory (``friction_model: lugre``). The
    fused estimator has its own RISE observer, always with the friction with memory
    (SECA_MODEL.md §7: a standstill bias of τ̂L costs 570 times as much in T̂c).
    """
    if not (np.isfinite(theta) and np.isfinite(x2) and np.isfinite(u)):
        return REJECT_NONFINITE
    status = OK
    clock = st.clock
    if clock.started != 0:
        if stamp_ns <= clock.last_ns:
            return REJECT_ORDER
        dt = (stamp_ns - clock.last_ns) * 1e-9
        if dt > cfg.bank.gap:
            restart(st.pi)
            restart(st.rise)
            st.friction.z = 0.0
            restart(st.fused_rise)          # the motor's friction memory is kept
            reset_dynamics(st.fused)
            status = OK_AFTER_RESET
    else:
        dt = 0.0
    # The fused estimator restarts after a gap exactly as at the first sample.
    dt_fu = 0.0 if status == OK_AFTER_RESET else dt
    clock.last_ns = stamp_ns
    clock.started = 1
    m = cfg.model
    tf = friction(st.friction, cfg.bank.with_memory != 0.0, dt, x2, m)
    tau_rise = -m.J_bar * rise_step(st.rise, cfg.rise, dt, x2, u, tf, m)
    tau_pi = -m.J_bar * pi_step(st.pi, cfg.pi, dt, x2, u, tf, m)
    out[O_RISE_LOAD] = tau_rise
    out[O_RISE_TC] = cfg.bank.tc_per_tau * tau_rise                 # (12)
    out[O_RISE_FN] = cfg.bank.fn_per_tau * tau_rise
    out[O_PI_LOAD] = tau_pi
    out[O_PI_TC] = cfg.bank.tc_per_tau * tau_pi
    out[O_PI_FN] = cfg.bank.fn_per_tau * tau_pi
    tau_fu = -m.J_bar * rise_step(st.fused_rise, cfg.fused_rise, dt_fu, x2, u,
                                  lugre_friction(st.fused_friction, dt_fu, x2, m), m)
    fusion_step(st.fused, cfg.fusion, px, pf, dt_fu, theta, x2, tau_fu, out[O_FU:O_SG])
    out[O_FU_LOAD] = out[O_FU + U_LOAD]
    sigma_step(cfg.sigma, px, pf, st.fused, out[O_FU:O_SG], theta, tau_fu, out[O_SG:])
    return status


@njit(cache=True)
def bank_update(st_buf: np.ndarray, cfg_buf: np.ndarray, px: np.ndarray, pf: np.ndarray,
                stamp_ns: int, theta: float, x2: float, u: float, out: np.ndarray) -> int:
    """:func:`bank_step` on the records in their byte buffers (the live node's call)."""
    return bank_step(st_buf.view(BANK_STATE)[0], cfg_buf.view(BANK_CONFIG)[0], px, pf,
                     stamp_ns, theta, x2, u, out)


@njit(cache=True)
def bank_run(st_buf: np.ndarray, cfg_buf: np.ndarray, px: np.ndarray, pf: np.ndarray,
             stamps_ns: np.ndarray, theta: np.ndarray, x2: np.ndarray, u: np.ndarray,
             out: np.ndarray, status: np.ndarray) -> None:
    """bank_step over arrays; ``out[i, k]`` is output i of sample k (one contiguous row
    per output: the columns need no copy), NaN for a rejected sample."""
    st = st_buf.view(BANK_STATE)[0]
    cfg = cfg_buf.view(BANK_CONFIG)[0]
    row = np.empty(out.shape[0])
    for k in range(len(stamps_ns)):
        s = bank_step(st, cfg, px, pf, stamps_ns[k], theta[k], x2[k], u[k], row)
        status[k] = s
        if s == OK or s == OK_AFTER_RESET:
            out[:, k] = row
        else:
            out[:, k] = np.nan


@njit(cache=True)
def bank_reset(st_buf: np.ndarray) -> None:
    """The fused estimator's part of :meth:`EstimatorBank.reset` (its restart after a gap)."""
    reset_dynamics(st_buf.view(BANK_STATE)[0].fused)


class Estimates(NamedTuple):
    """Load torque τ̂L [N m], clutch torque T̂c [N m] and normal force F̂n [N] of RISE and PI
    (the paper's map (12)) and of the fused estimator (SECA_MODEL.md §7), μ̂ (NaN where
    undefined) and the kiss point x̂kiss [m] of plate travel."""

    rise_load: float
    rise_clutch: float
    rise_normal_force: float
    pi_load: float
    pi_clutch: float
    pi_normal_force: float
    reset: bool = False
    fused_load: float = math.nan
    fused_clutch: float = math.nan
    fused_normal_force: float = math.nan
    mu_hat: float = math.nan
    kiss_point: float = math.nan
    gate_open: bool = False
    kiss_changed: bool = False
    # SECA_MODEL.md §8: T̂c, F̂n, μ̂ and τ̂L from position with μ held from the last slip
    hold: bool = False
    fused_clutch_sigma: float = 0.0            # σ(T̂c) [N m], SECA_MODEL.md §9
    fused_normal_force_sigma: float = 0.0      # σ(F̂n) [N]


@dataclass
class BatchResult:
    """Columns of :meth:`EstimatorBank.run_batch`, NaN where a sample was rejected."""

    rise_load: np.ndarray
    rise_clutch: np.ndarray
    rise_normal_force: np.ndarray
    pi_load: np.ndarray
    pi_clutch: np.ndarray
    pi_normal_force: np.ndarray
    status: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    fused_load: np.ndarray | None = None
    fused_clutch: np.ndarray | None = None
    fused_normal_force: np.ndarray | None = None
    mu_hat: np.ndarray | None = None
    kiss_hat: np.ndarray | None = None
    gate: np.ndarray | None = None
    fit_event: np.ndarray | None = None
    hold: np.ndarray | None = None          # 1.0 where the fused outputs are a hold's (§8)
    fused_clutch_sigma: np.ndarray | None = None
    fused_normal_force_sigma: np.ndarray | None = None


GAIN_NAMES = ("gamma0", "rise_ks", "rise_alpha", "rise_k1", "gap_reset")


class EstimatorBank:
    """RISE and PI on the nominal model and the fused estimator, one shared input check
    and clock. ``kiss`` starts the fused estimator from a learned kiss point [m]."""

    def __init__(self, params: SecaParams, literal_eq24: bool = False,
                 kiss: float | None = None):
        self.params = params
        self._cfg_buf, self._st_buf = new_buffer(BANK_CONFIG), new_buffer(BANK_STATE)
        self._cfg = cfg = record(self._cfg_buf, BANK_CONFIG)
        self._st = st = record(self._st_buf, BANK_STATE)
        plant, ob = params.plant, params.observer
        cfg["model"] = pack_model(plant)

        cb, sb = self._cfg_buf, self._st_buf

        def parts(gains: str, state: str, friction: str) -> dict[str, np.ndarray]:
            """An observer's records: slices of the bank's buffers."""
            return {"model": field_buffer(cb, BANK_CONFIG, "model"),
                    "gains": field_buffer(cb, BANK_CONFIG, gains),
                    "state": field_buffer(sb, BANK_STATE, state),
                    "friction": field_buffer(sb, BANK_STATE, friction)}

        # The three observers, composed from the bank's records: the compiled step writes
        # the very state and reads the very gains their update() does.
        self.rise = RISEObserver(plant, ob.rise_ks, ob.rise_alpha, ob.rise_k1, literal_eq24,
                                 ob.friction_model, parts("rise", "rise", "friction"))
        self.pi = PIObserver(plant, ob.gamma0, ob.friction_model,
                             parts("pi", "pi", "friction"))
        self.fused_rise = RISEObserver(plant, ob.rise_ks, ob.rise_alpha, ob.rise_k1, False,
                                       "lugre", parts("fused_rise", "fused_rise",
                                                      "fused_friction"))
        fn_per_tau, tc_per_tau = clutch_map(plant, ob.mu0)
        cfg["bank"]["fn_per_tau"], cfg["bank"]["tc_per_tau"] = fn_per_tau, tc_per_tau
        self._apply_gains(ob)
        fusion_config, self._px, self._pf = pack_fusion(params)
        cfg["fusion"] = fusion_config
        st["fused"] = initial_state(fusion_config, kiss)
        cfg["sigma"] = uncertainty.pack_uncertainty(params, fusion_config)
        self._fused = st["fused"]
        self._row = np.zeros(N_OUT)
        self.samples = 0
        self.resets = 0
        self.rejected: dict[str, int] = {r: 0 for r in STATUS_REASONS.values()}

    # -- gains ---------------------------------------------------------------
    def _apply_gains(self, ob: ObserverParams) -> None:
        self.gains = ob
        self.pi.gains["gamma0"] = ob.gamma0
        for rise in (self.rise, self.fused_rise):
            rise.gains["ks"], rise.gains["alpha"] = ob.rise_ks, ob.rise_alpha
            rise.gains["k1"] = ob.rise_k1
        self._cfg["bank"]["gap"] = ob.gap_reset
        self._cfg["bank"]["with_memory"] = 1.0 if ob.friction_model == "lugre" else 0.0

    def set_gains(self, **gains: float) -> None:
        """Change observer gains at run time; ParamError (old gains kept) if one is bad."""
        for name, value in gains.items():
            if name not in GAIN_NAMES:
                raise ParamError(f"observer.{name}: not a run-time gain ({', '.join(GAIN_NAMES)})")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamError(f"observer.{name}: expected a number, got {value!r}")
            if not np.isfinite(value) or value <= 0.0:
                raise ParamError(f"observer.{name}: must be finite and positive, got {value!r}")
        self._apply_gains(replace(self.gains, **{k: float(v) for k, v in gains.items()}))

    # -- fused estimator -----------------------------------------------------
    @property
    def kiss_point(self) -> float:
        """The fused estimator's current kiss point x̂kiss [m] of plate travel."""
        return float(self._fused["kiss"])

    @property
    def kiss_learned(self) -> bool:
        """True once a kiss point was learned (or loaded from a state file)."""
        return bool(self._fused["learned"])

    @property
    def kiss_spread(self) -> float:
        """1σ of the kiss point in force [m] (its fit's spread; SECA_MODEL.md §9)."""
        return float(self._fused["kiss_sd"])

    @property
    def engagements(self) -> int:
        """Contact-gate openings seen so far."""
        return int(self._fused["engagements"])

    @property
    def kiss_fits(self) -> tuple[int, int]:
        """(accepted, rejected) touch-point fits so far."""
        return int(self._fused["accepted"]), int(self._fused["rejected"])

    # -- per sample ----------------------------------------------------------
    def reset(self) -> None:
        """Forget the observer states; the next sample starts them again. What the
        fused estimator learned (kiss point, engagements) is kept."""
        for observer in (self.pi, self.rise, self.fused_rise):
            observer.reset()
        bank_reset(self._st_buf)
        self._st["clock"]["last_ns"], self._st["clock"]["started"] = 0, 0

    def update(self, stamp_ns: int, theta_m: float, omega_m: float,
               u_volts: float) -> Estimates | None:
        """One sample: stamp [ns, integer], θm [rad], ωm [rad/s], u [V].

        Returns None for a rejected sample (non-finite value, stamp not after the
        previous one), counted in :attr:`rejected`; the observers are unchanged.
        """
        kiss_before = self._fused["kiss"]
        s = bank_update(self._st_buf, self._cfg_buf, self._px, self._pf, int(stamp_ns),
                        float(theta_m), float(omega_m), float(u_volts), self._row)
        if s == REJECT_NONFINITE or s == REJECT_ORDER:
            self.rejected[STATUS_REASONS[s]] += 1
            return None
        self.samples += 1
        if s == OK_AFTER_RESET:
            self.resets += 1
        r = self._row.tolist()
        return Estimates(r[0], r[1], r[2], r[3], r[4], r[5], s == OK_AFTER_RESET,
                         r[O_FU_LOAD], r[O_FU + U_TC], r[O_FU + U_FN], r[O_FU + U_MU],
                         r[O_FU + U_KISS], r[O_FU + U_GATE] != 0.0,
                         r[O_FU + U_KISS] != kiss_before, r[O_FU + U_HOLD] != 0.0,
                         r[O_SG + V_TC], r[O_SG + V_FN])

    # -- offline -------------------------------------------------------------
    def run_batch(self, stamps_ns: np.ndarray, theta_m: np.ndarray, omega_m: np.ndarray,
                  u_volts: np.ndarray) -> BatchResult:
        """All samples in one compiled loop, continuing from the current state."""
        n = len(stamps_ns)
        out = np.empty((N_OUT, n))
        status = np.empty(n, dtype=np.int8)
        # C-contiguous and writeable: one compiled signature (a read-only view of a
        # decoded buffer would make numba compile a second one).
        req = ("C", "W")
        bank_run(self._st_buf, self._cfg_buf, self._px, self._pf,
                 np.require(stamps_ns, np.int64, req),
                 np.require(theta_m, np.float64, req),
                 np.require(omega_m, np.float64, req), np.require(u_volts, np.float64, req),
                 out, status)
        counts = {reason: int(np.count_nonzero(status == code))
                  for code, reason in STATUS_REASONS.items()}
        n_reset = int(np.count_nonzero(status == OK_AFTER_RESET))
        for reason, c in counts.items():
            self.rejected[reason] += c
        self.samples += n - sum(counts.values())
        self.resets += n_reset
        counts["resets"] = n_reset
        col = list(out)                 # views of the outputs' rows
        return BatchResult(col[0], col[1], col[2], col[3], col[4], col[5], status, counts,
                           col[O_FU_LOAD], col[O_FU + U_TC], col[O_FU + U_FN],
                           col[O_FU + U_MU], col[O_FU + U_KISS], col[O_FU + U_GATE],
                           col[O_FU + U_EVENT], col[O_FU + U_HOLD],
                           col[O_SG + V_TC], col[O_SG + V_FN])
