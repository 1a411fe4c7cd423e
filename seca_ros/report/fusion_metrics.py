"""The fused estimator's columns of an EstimateSeries, and the true μ beside μ̂.

(The engagement windows of SECA_MODEL.md §7 and the ``fusion`` block of metrics.json
are summed by :mod:`seca_ros.report.running`.)
"""

from __future__ import annotations

import numpy as np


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
