"""metrics.json as running sums: the windows of SECA_MODEL.md §6/§7 fed chunk by chunk.

:class:`RunningMetrics` takes a run's :class:`~seca_ros.report.metrics.EstimateSeries`
in consecutive chunks and keeps only bounded state: per window the count, sum of squares
and largest magnitude of each error, the sums behind μ̂, σ and the 2σ coverage; the
samples around the contact (settling time and ramp lag need the 20 ms moving average
there and the final true τL, known only at the end); the open engagement's rows (its
engaged window is where the true Tc reaches 90 % of *its* peak, known when it closes),
in memory up to :data:`RUN_MEMORY_ROWS` and in an unlinked temporary file beyond. Every
sum is accumulated sample by sample in a compiled loop, in an order fixed by the data
(never by where the chunks are cut), so a run fed in many chunks gives the same
metrics, bit for bit, as in one.

Which windows a run reports is only known at its end (the time windows of the contact
and the scenario's engagement, or the runs of §7 when there are several engagements),
and so is whether the contact comes from the truth or from the scenario: every
candidate is summed, the right ones are picked by :meth:`RunningMetrics.result`.
"""

from __future__ import annotations

import math

import numpy as np

from seca_ros.report.windows import (
    H_HIT,
    H_META,
    H_POST,
    NS,
    NX,
    R_ENGAGED,
    R_FREE_BEFORE,
    R_FREE_BETWEEN,
    R_SLIP,
    S_ABS,
    S_COV,
    S_MU,
    S_MUN,
    S_MUT,
    S_MUTN,
    S_OKN,
    S_SG,
    S_SGN,
    S_TCN,
    S_TCSS,
    X_E,
    X_FN,
    X_GATE,
    X_KISS,
    X_KISST,
    X_LEVEL,
    X_MU,
    X_MUT,
    X_SIG,
    X_T,
    X_TC,
    Capture,
    Detector,
    Steps,
    merge,
    settling_time,
    time_windows,
)

ESTIMATORS = ("rise", "pi", "fused")
WINDOWS = ("free", "slip", "engaged")
RAMP_START_S, RAMP_STOP_S = 0.05, 0.5

def _rms(st: np.ndarray, j: int) -> dict | None:
    n = st[3 * j]
    if n == 0:
        return None
    return {"rms": float(np.sqrt(st[3 * j + 1] / n)), "max": float(st[3 * j + 2])}


def _ratio(num: float, den: float) -> float | None:
    return float(num / den) if den > 0 else None


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _json_num(x) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


class RunningMetrics:
    """metrics.json of a run fed as consecutive EstimateSeries chunks (``t`` from the
    run's first sample); :meth:`result` once it ended. ``meta``: the scenario's times."""

    def __init__(self, meta) -> None:
        self.meta = meta
        self.samples = 0
        self.first = True
        self.fused = self.truth_fn = self.gate = False
        self.has_truth = False
        self.t_hit: float | None = None
        self.time_b = np.zeros((3, 3, NS))               # H_* x free/slip/engaged
        self.detectors: dict[str, Detector] = {}
        self.steps = Steps()
        self.capture_hit = Capture()
        self.capture_meta = Capture(meta.t_contact) if meta.t_contact is not None else None
        self.last_truth_load = math.nan
        self.last_kiss = self.last_kiss_true = math.nan
        self.gate_runs = 0
        self.gate_prev = False

    def _matrix(self, s) -> np.ndarray:
        n = len(s.t)
        x = np.full((NX, n), np.nan)
        x[X_T] = s.t
        if s.truth_load is not None:
            for i, name in enumerate(ESTIMATORS):
                if name == "fused" and not self.fused:
                    continue
                x[X_E + 2 * i] = s.column(f"{name}_load") - s.column("truth_load")
                x[X_E + 2 * i + 1] = s.column(f"{name}_clutch") - s.column("truth_clutch")
        for row, name in ((X_MU, "mu_hat"), (X_MUT, "truth_mu"), (X_SIG, "fused_clutch_sigma"),
                          (X_TC, "fused_clutch"), (X_LEVEL, "truth_clutch"),
                          (X_FN, "truth_normal_force"), (X_GATE, "fused_gate"),
                          (X_KISS, "kiss_hat"), (X_KISST, "truth_kiss")):
            if getattr(s, name) is not None:
                x[row] = s.column(name)
        return x

    def feed(self, s) -> None:
        """The next chunk of the run (an EstimateSeries of consecutive samples)."""
        n = len(s.t)
        if self.first:
            self.first = False
            self.fused = s.fused_load is not None
            self.truth_fn = s.truth_normal_force is not None
            self.gate = s.fused_gate is not None
            # §7: runs of the true Fn where the run has truth, else of the fused gate
            if self.truth_fn and s.truth_load is not None:
                self.detectors["truth"] = Detector(X_LEVEL, True)
            elif self.gate:
                self.detectors["gate"] = Detector(X_TC, False)
        if n == 0:
            return
        self.samples += n
        x = self._matrix(s)
        t = x[X_T]
        self.steps.feed(t)
        tl = x[X_E]
        if s.truth_load is not None:
            truth = np.asarray(s.truth_load, float)
            fin = np.flatnonzero(np.isfinite(truth))
            if fin.size:
                self.has_truth = True
                self.last_truth_load = float(truth[fin[-1]])
        for attr, row in (("last_kiss", X_KISS), ("last_kiss_true", X_KISST)):
            fin = np.flatnonzero(np.isfinite(x[row]))
            if fin.size:
                setattr(self, attr, float(x[row, fin[-1]]))
        if self.gate:
            g = np.nan_to_num(x[X_GATE], nan=0.0) > 0.0
            prev = np.concatenate([[self.gate_prev], g[:-1]])
            self.gate_runs += int(np.count_nonzero(g & ~prev))
            self.gate_prev = bool(g[-1])
        # the first true contact: samples before it are in the time windows twice
        split = n
        fn_on = np.nan_to_num(x[X_FN], nan=0.0) > 0.0
        if self.t_hit is None and self.truth_fn:
            hit = np.flatnonzero(fn_on)
            if hit.size:
                split = int(hit[0])
        elif self.t_hit is not None:
            split = 0
        te = self.meta.t_engaged
        cap = np.column_stack([t, tl, x[X_E + 2], x[X_E + 4]])
        if split > 0:
            if te is not None:
                time_windows(self.time_b[H_HIT], x, 0, split, math.inf, te, True)
                if self.meta.t_contact is not None:
                    time_windows(self.time_b[H_META], x, 0, split, self.meta.t_contact, te,
                                  False)
            self.capture_hit.feed(cap[:split])
        if split < n:
            if self.t_hit is None:
                self.t_hit = float(t[split])
                self.capture_hit.start = self.t_hit
            if te is not None:
                time_windows(self.time_b[H_POST], x, split, n, self.t_hit, te, False)
            self.capture_hit.feed(cap[split:])
        if self.capture_meta is not None:
            self.capture_meta.feed(cap)
        det = self.detectors.get("truth")
        if det is not None:
            det.feed(x, fn_on)
        det = self.detectors.get("gate")
        if det is not None:
            det.feed(x, np.nan_to_num(x[X_GATE], nan=0.0) > 0.0)

    # -- the end -------------------------------------------------------------
    def result(self) -> dict:
        """metrics.json content, exactly the keys of INTERFACES.md."""
        for det in self.detectors.values():
            det.finish()
        dt = self.steps.median()
        rate = None if dt is None else 1.0 / dt
        tc = self.t_hit if self.t_hit is not None else self.meta.t_contact
        te = self.meta.t_engaged
        det = next(iter(self.detectors.values()), None)
        runs = det.runs if det is not None else []
        if len(runs) > 1 or (runs and (tc is None or te is None)):
            # several engagements, or no times from truth or a scenario: §7's runs
            b = det.buckets
            windows = {"free": b[R_FREE_BEFORE].copy(), "slip": b[R_SLIP],
                       "engaged": b[R_ENGAGED]}
            merge(windows["free"], b[R_FREE_BETWEEN])
            before, between = b[R_FREE_BEFORE], b[R_FREE_BETWEEN]
            tc = runs[0].t_contact if tc is None else tc
            te = runs[0].t_engaged
        else:
            windows = {}
            pre = H_HIT if self.t_hit is not None else H_META
            for i, w in enumerate(WINDOWS):
                windows[w] = self.time_b[H_POST, i].copy()
                merge(windows[w], self.time_b[pre, i])
                if tc is None or te is None:
                    windows[w] = np.zeros(NS)
            before, between = self.time_b[pre, 0], self.time_b[H_POST, 0]
            if tc is None or te is None:
                before, between = np.zeros(NS), np.zeros(NS)
        estimators = {}
        for i, name in enumerate(ESTIMATORS):
            if name == "fused" and not self.fused:
                continue
            entry: dict = {}
            for q, key in enumerate(("load_torque", "clutch_torque")):
                entry[key] = {w: (_rms(windows[w], 2 * i + q) if self.has_truth else None)
                              for w in WINDOWS}
            entry["settling_time_s"] = None
            if self.has_truth and tc is not None:
                rows = self._capture(tc)
                if rows is not None:
                    entry["settling_time_s"] = settling_time(
                        rows[:, 0], rows[:, 1 + i], _num(self.last_truth_load), tc, dt)
            estimators[name] = entry
        out = {
            "scenario": self.meta.scenario,
            "samples": int(self.samples),
            "rate_hz": round(rate, 6) if rate is not None else None,
            "contact_time_s": _json_num(tc) if tc is not None else None,
            "engaged_time_s": _json_num(te) if te is not None else None,
            "estimators": estimators,
        }
        if self.fused:
            out["fusion"] = self._fusion(runs, det, windows["engaged"], before, between)
        return out

    def _capture(self, tc: float) -> np.ndarray | None:
        if self.t_hit is not None and tc == self.t_hit:
            return self.capture_hit.rows()
        if self.capture_meta is not None and tc == self.meta.t_contact:
            return self.capture_meta.rows()
        return None

    def ramp_lag(self, tc: float | None) -> dict[str, float | None]:
        """Mean load-torque error of each estimator over [tc + 0.05, tc + 0.5] s (the
        PI's lag while the load ramps shows as a negative mean); after :meth:`result`."""
        rows = self._capture(tc) if (self.has_truth and tc is not None) else None
        out = {}
        for i, name in enumerate(ESTIMATORS):
            if rows is None:
                out[name] = None
                continue
            t = rows[:, 0]
            e = rows[(t >= tc + RAMP_START_S) & (t <= tc + RAMP_STOP_S), 1 + i]
            e = e[np.isfinite(e)]
            out[name] = float(e.mean()) if e.size else None
        return out

    def _fusion(self, runs, det, engaged, before, between) -> dict:
        from_truth = det is not None and det.from_truth
        per = []
        for r in runs:
            e_rms = _rms(r.engaged, 5)
            e_rms = e_rms["rms"] if (e_rms and from_truth) else None
            slip = _rms(r.slip, 5)
            per.append({
                "t_contact_s": r.t_contact,
                "tc_peak_true": _num(r.peak),
                "fused_clutch_engaged_rms": e_rms,
                "mu_hat_mean": _ratio(r.engaged[S_MU], r.engaged[S_MUN]),
                "mu_true_mean": (_ratio(r.engaged[S_MUT], r.engaged[S_MUTN]) if from_truth
                                 else None),
                "kiss_hat_m": _num(r.kiss),
                "kiss_true_m": _num(r.kiss_true),
                "fused_clutch_engaged_rms_pct": (100.0 * e_rms / r.peak
                                                 if e_rms is not None and r.peak else None),
                "fused_clutch_slip_rms": slip["rms"] if (slip and from_truth) else None,
                "gate_delay_s": (float(r.gate_t - r.t_contact)
                                 if from_truth and np.isfinite(r.gate_t) else None),
            })

        def open_rms(st):
            return float(np.sqrt(st[S_TCSS] / st[S_TCN])) if st[S_TCN] > 0 else None
        cover = abs_err = None
        if from_truth and engaged[S_OKN] > 0:
            cover = float(engaged[S_COV] / engaged[S_OKN])
            abs_err = float(engaged[S_ABS] / engaged[S_OKN])
        return {
            "mu_hat_engaged_mean": _ratio(engaged[S_MU], engaged[S_MUN]),
            "mu_true": _ratio(engaged[S_MUT], engaged[S_MUTN]) if from_truth else None,
            "kiss_point_m": _num(self.last_kiss),
            "kiss_point_true_m": _num(self.last_kiss_true),
            "engagements": self.gate_runs if self.gate else len(runs),
            "per_engagement": per,
            "clutch_open_rms_before_contact": open_rms(before) if from_truth else None,
            "clutch_open_rms_between": open_rms(between) if from_truth else None,
            "coverage_2sigma": cover,
            "sigma_engaged_mean": _ratio(engaged[S_SG], engaged[S_SGN]),
            "clutch_abs_error_engaged_mean": abs_err,
        }

    def engagement_peaks(self) -> list[float | None]:
        """Per engagement of ``per_engagement``: the fused T̂c's peak from its contact to
        the next one's (or the end); after :meth:`result`."""
        det = next(iter(self.detectors.values()), None)
        return [] if det is None else [_num(r.tc_peak) for r in det.runs]
