"""Engagement windows of SECA_MODEL.md §7 and the ``fusion`` block of metrics.json.

Engagement i is a run of samples with true Fn > 0; its engaged window is where the
true Tc is at least 90 % of that run's peak, its slip window the rest of the run;
free = true Fn = 0. Without truth, the fused estimator's own contact gate defines the
runs (and its own T̂c their peaks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

ENGAGED_FRACTION = 0.9


@dataclass(frozen=True)
class Engagement:
    start: int               # first sample of the run
    stop: int                # one past its last sample
    t_contact: float         # [s]
    t_engaged: float         # first sample of the engaged window [s]
    engaged: np.ndarray      # bool over [start, stop)
    peak: float | None       # true Tc peak [N m] (None without truth)


@dataclass
class Engagements:
    runs: list[Engagement]
    from_truth: bool
    masks: dict[str, np.ndarray] = field(default_factory=dict)


def _col(x: np.ndarray | None, n: int) -> np.ndarray:
    return np.full(n, np.nan) if x is None else np.asarray(x, float)


def _runs(on: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate(([0], on.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def engagement_windows(series) -> Engagements:
    """The §7 runs of a series (truth if it has any, else the estimator's gate)."""
    t = np.asarray(series.t, float)
    n = len(t)
    fn = series.truth_normal_force
    if series.has_truth and fn is not None:
        on = np.nan_to_num(np.asarray(fn, float), nan=0.0) > 0.0
        level = _col(series.truth_clutch, n)
        from_truth = True
    elif series.fused_gate is not None:
        on = np.nan_to_num(np.asarray(series.fused_gate, float), nan=0.0) > 0.0
        level = _col(series.fused_clutch, n)
        from_truth = False
    else:
        return Engagements([], False, {})
    runs = []
    engaged_all = np.zeros(n, bool)
    for a, b in _runs(on):
        seg = np.nan_to_num(level[a:b], nan=0.0)
        peak = float(seg.max()) if seg.size else 0.0
        eng = seg >= ENGAGED_FRACTION * peak if peak > 0.0 else np.zeros(b - a, bool)
        engaged_all[a:b] = eng
        te = float(t[a + int(np.argmax(eng))]) if eng.any() else float(t[b - 1])
        runs.append(Engagement(a, b, float(t[a]), te, eng, peak if from_truth else None))
    masks = {"free": ~on, "slip": on & ~engaged_all, "engaged": engaged_all}
    return Engagements(runs, from_truth, masks)


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _mean(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else None


def _last(x: np.ndarray) -> float | None:
    f = np.flatnonzero(np.isfinite(x))
    return float(x[f[-1]]) if f.size else None


def fusion_block(series, runs: Engagements, masks: dict[str, np.ndarray]) -> dict:
    """``fusion`` of metrics.json: μ̂, the kiss point and each engagement (INTERFACES.md)."""
    n = len(series.t)
    t = np.asarray(series.t, float)
    mu_hat = _col(series.mu_hat, n)
    mu_true = _col(series.truth_mu, n)
    kiss = _col(series.kiss_hat, n)
    kiss_true = _col(series.truth_kiss, n)
    tc_hat = _col(series.fused_clutch, n)
    tc_true = _col(series.truth_clutch, n)
    gate = np.nan_to_num(_col(series.fused_gate, n), nan=0.0) > 0.0
    engaged = masks.get("engaged", np.zeros(n, bool))
    defined = engaged & np.isfinite(mu_hat)
    err = tc_hat - tc_true
    per = []
    for r in runs.runs:   # on the run's own slice: 240 runs of a 10-minute bag cost 0.2 s
        sl = slice(r.start, r.stop)
        eng, slip = r.engaged, ~r.engaged
        m_def = eng & np.isfinite(mu_hat[sl])
        # how late the gate opened after the true contact (within the run)
        g_run = np.flatnonzero(gate[sl])
        delay = float(t[r.start + g_run[0]] - r.t_contact) if (runs.from_truth and
                                                                g_run.size) else None
        e_rms = _rms(err[sl][eng]) if runs.from_truth else None
        per.append({
            "t_contact_s": r.t_contact,
            "tc_peak_true": _num(r.peak),
            "fused_clutch_engaged_rms": e_rms,
            "mu_hat_mean": _mean(mu_hat[sl][m_def]),
            "mu_true_mean": _mean(mu_true[sl][m_def]) if runs.from_truth else None,
            "kiss_hat_m": _last(kiss[sl]),
            "kiss_true_m": _last(kiss_true[sl]),
            "fused_clutch_engaged_rms_pct": (100.0 * e_rms / r.peak
                                             if e_rms is not None and r.peak else None),
            "fused_clutch_slip_rms": _rms(err[sl][slip]) if runs.from_truth else None,
            "gate_delay_s": delay,
        })
    free = masks.get("free", np.zeros(n, bool))
    first = runs.runs[0].start if runs.runs else n
    before = free & (np.arange(n) < first)
    between = free & (np.arange(n) >= first)
    return {
        "mu_hat_engaged_mean": _mean(mu_hat[defined]),
        "mu_true": _mean(mu_true[defined]) if runs.from_truth else None,
        "kiss_point_m": _last(kiss),
        "kiss_point_true_m": _last(kiss_true),
        "engagements": int(len(_runs(gate))) if series.fused_gate is not None else len(runs.runs),
        "per_engagement": per,
        "clutch_open_rms_before_contact": _rms(tc_hat[before]) if runs.from_truth else None,
        "clutch_open_rms_between": _rms(tc_hat[between]) if runs.from_truth else None,
        **trust_block(series, engaged, err if runs.from_truth else None),
    }


def trust_block(series, engaged: np.ndarray, err: np.ndarray | None) -> dict:
    """SECA_MODEL.md §9 over the engaged window: ``coverage_2sigma`` (the fraction of
    samples with |T̂c − Tc| ≤ 2 σ(T̂c); None without truth or σ) and ``sigma_engaged_mean``
    [N m]; with truth also the error it stands for (``clutch_abs_error_engaged_mean``)."""
    n = len(series.t)
    sigma = _col(series.fused_clutch_sigma, n)
    has = engaged & np.isfinite(sigma)
    cover = None
    abs_err = None
    if err is not None:
        ok = has & np.isfinite(err)
        if ok.any():
            cover = float(np.mean(np.abs(err[ok]) <= 2.0 * sigma[ok]))
            abs_err = float(np.mean(np.abs(err[ok])))
    return {"coverage_2sigma": cover, "sigma_engaged_mean": _mean(sigma[has]),
            "clutch_abs_error_engaged_mean": abs_err}


def truth_mu(truth_clutch: np.ndarray | None, truth_normal_force: np.ndarray | None,
             rc: float, min_force: float) -> np.ndarray | None:
    """True μ = Tc/(Rc Fn) where Fn ≥ ``min_force`` (as μ̂ is defined), NaN elsewhere."""
    if truth_clutch is None or truth_normal_force is None:
        return None
    fn = np.asarray(truth_normal_force, float)
    out = np.full(len(fn), np.nan)
    ok = np.nan_to_num(fn, nan=0.0) >= min_force
    out[ok] = np.asarray(truth_clutch, float)[ok] / (rc * fn[ok])
    return out


def fused_fields(est, params, truth_clutch: np.ndarray | None = None,
                 truth_normal_force: np.ndarray | None = None,
                 truth_kiss: np.ndarray | None = None,
                 reference_clutch: np.ndarray | None = None) -> dict:
    """The fused columns of an EstimateSeries from a BatchResult (``est``) and truth
    (and a measured clutch torque, ``reference_clutch``, if there is one)."""
    return {
        "fused_load": est.fused_load, "fused_clutch": est.fused_clutch,
        "fused_normal_force": est.fused_normal_force, "mu_hat": est.mu_hat,
        "kiss_hat": est.kiss_hat, "fused_gate": est.gate,
        "truth_mu": truth_mu(truth_clutch, truth_normal_force, params.plant.Rc,
                             params.fusion.mu_min_force),
        "truth_kiss": truth_kiss, "fused_clutch_sigma": est.fused_clutch_sigma,
        "reference_clutch": reference_clutch,
    }


def fused_fields_from_topics(data, params, gate: np.ndarray | None = None) -> dict:
    """The fused columns from a bag's recorded fused topics (RunData ``data``): μ̂ is
    ``torque.z / (Rc force.z)`` of /seca/fused/clutch where force.z ≥ mu_min_force
    (INTERFACES.md), the kiss point the latched value held at each sample. ``gate``:
    the contact gate, if known (it is not a topic; an offline re-run gives it)."""
    tc, fn = data.get("fused_clutch"), data.get("fused_normal_force")
    mu = None
    if tc is not None and fn is not None:
        mu = np.full(len(tc), np.nan)
        ok = np.nan_to_num(fn, nan=0.0) >= params.fusion.mu_min_force
        mu[ok] = tc[ok] / (params.plant.Rc * fn[ok])
    return {
        "fused_load": data.get("fused_load"), "fused_clutch": tc, "fused_normal_force": fn,
        "mu_hat": mu, "kiss_hat": data.get("kiss_hat"), "fused_gate": gate,
        "truth_mu": truth_mu(data.get("truth_clutch"), data.get("truth_normal_force"),
                             params.plant.Rc, params.fusion.mu_min_force),
        "truth_kiss": data.get("truth_kiss"),
        "fused_clutch_sigma": data.get("fused_clutch_sigma"),
        "reference_clutch": data.get("reference_clutch"),
    }
