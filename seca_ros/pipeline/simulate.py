"""A scenario on the embedded simulator, then the three estimators over its samples:
the core of ``seca simulate`` (and of the tests and benchmarks that simulate), no ROS.

:func:`simulate_chunks` is the one path: the rig's samples in chunks
(:func:`~seca_ros.scenario.rig.iter_scenario`), each through the same
:class:`~seca_ros.estimation.bank.EstimatorBank` (its state carried across chunks), so
the estimates do not depend on the chunk size. :func:`simulate_report` streams them
into the report files and the bag in bounded memory; :func:`simulate` keeps a whole
(short) run in memory for tests and benchmarks.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from seca_ros.estimation.bank import BatchResult, EstimatorBank
from seca_ros.estimation.observers import theorem1_check
from seca_ros.io.session import RunBagWriter
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta
from seca_ros.report.report import ReportStream
from seca_ros.scenario.reference import ReferenceSensor
from seca_ros.scenario.rig import CHUNK_SAMPLES, ScenarioRun, iter_scenario
from seca_ros.scenario.scenarios import Scenario, get_scenario

THEOREM1_SPAN_S = 60.0    # Theorem 1's ρ1, ρ2 from the first minute's true τL (bounded)


def simulate_chunks(scenario: Scenario, size: int = CHUNK_SAMPLES
                    ) -> Iterator[tuple[ScenarioRun, BatchResult, EstimateSeries]]:
    """(rig columns, estimates, report columns) of consecutive chunks of the run."""
    bank = EstimatorBank(scenario.nominal_params)
    reference = None
    if scenario.true_params.sensor.reference_clutch:       # a torque sensor (§9)
        reference = ReferenceSensor(scenario.true_params.sensor)
    for run in iter_scenario(scenario, size):
        est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
        ref = None
        if reference is not None:
            ref = run.reference_clutch = reference.measure_all(run.clutch_torque)
        series = EstimateSeries(run.t, run.theta_m, run.omega_m, run.u_volts,
                                est.rise_load, est.pi_load, est.rise_clutch, est.pi_clutch,
                                run.tau_load, run.clutch_torque, run.normal_force,
                                **fused_fields(est, scenario.nominal_params, run.clutch_torque,
                                               run.normal_force, run.kiss_point, ref))
        yield run, est, series


def _join(parts: list, cls):
    return cls(**{f.name: (None if getattr(parts[0], f.name) is None else
                           np.concatenate([getattr(p, f.name) for p in parts])
                           if isinstance(getattr(parts[0], f.name), np.ndarray)
                           else getattr(parts[0], f.name))
                  for f in fields(cls)})


def simulate(scenario_name: str, params_file: str | list[str] | None = None):
    """Run a scenario and the three estimators, the whole run in memory; returns
    (scenario, run, batch, series)."""
    scenario = get_scenario(scenario_name, load_params(params_file))
    runs, ests, series = [], [], []
    for run, est, s in simulate_chunks(scenario, max(1, scenario.n_samples)):
        runs.append(run)
        ests.append(est)
        series.append(s)
    run = _join(runs, ScenarioRun)
    if getattr(runs[0], "reference_clutch", None) is not None:
        run.reference_clutch = np.concatenate([r.reference_clutch for r in runs])
    est = _join(ests, BatchResult)
    est.counts = {k: sum(e.counts[k] for e in ests) for k in ests[0].counts}
    return scenario, run, est, _join(series, EstimateSeries)


@dataclass
class Simulated:
    """What a streamed simulation leaves besides its files: the metrics and the
    summary's figures (peak current and voltage, final truth, Theorem 1, ramp lag)."""

    scenario: Scenario
    metrics: dict
    peak_current: float = 0.0
    peak_u: float = 0.0
    final_tau_load: float = math.nan
    final_clutch_torque: float = math.nan
    theorem1: dict = field(default_factory=dict)
    ramp_lag: dict = field(default_factory=dict)


def simulate_report(scenario: Scenario, out: Path, *, bag_t0_ns: int | None = None,
                    figure=None, size: int = CHUNK_SAMPLES, fmt: str = "csv") -> Simulated:
    """Simulate ``scenario`` chunk by chunk into the report files in ``out`` (and, with
    ``bag_t0_ns``, the bag ``out/bag`` stamped t0 + k Ts) in bounded memory."""
    meta = ReportMeta(scenario.name, scenario.t_contact, scenario.t_engaged)
    stream = ReportStream(out, meta, scenario.n_samples, fmt=fmt, figure=figure)
    res = Simulated(scenario, {})
    th_t, th_tau = [], []
    try:
        with RunBagWriter(out / "bag") if bag_t0_ns is not None else _NoBag() as bag:
            for run, est, series in simulate_chunks(scenario, size):
                stream.feed(series)
                bag.write(run.stamps_ns + (bag_t0_ns or 0), run, est)
                res.peak_current = max(res.peak_current, float(np.max(np.abs(run.current))))
                res.peak_u = max(res.peak_u, float(np.max(np.abs(run.u_applied))))
                res.final_tau_load = float(run.tau_load[-1])
                res.final_clutch_torque = float(run.clutch_torque[-1])
                keep = run.t < THEOREM1_SPAN_S
                if keep.any():
                    th_t.append(run.t[keep])
                    th_tau.append(run.tau_load[keep])
            res.metrics = stream.close()
    except BaseException:
        stream.abort()
        raise
    nom = scenario.nominal_params
    res.theorem1 = theorem1_check(np.concatenate(th_t), np.concatenate(th_tau), nom.plant,
                                  nom.observer.rise_k1, nom.observer.rise_alpha)
    res.ramp_lag = stream.metrics.ramp_lag(res.metrics["contact_time_s"])
    return res


class _NoBag:
    """``--no-bag``: the bag writer's shape, writing nothing."""

    def __enter__(self) -> _NoBag:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def write(self, *_args: object) -> None:
        return None
