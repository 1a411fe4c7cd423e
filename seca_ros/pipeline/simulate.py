"""A scenario on the embedded simulator, then the three estimators over its samples:
the core of ``seca simulate`` (and of the tests and benchmarks that simulate), no ROS."""

from __future__ import annotations

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries
from seca_ros.scenario.reference import ReferenceSensor
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario


def simulate(scenario_name: str, params_file: str | list[str] | None = None):
    """Run a scenario and the three estimators; returns (scenario, run, batch, series)."""
    params = load_params(params_file)
    scenario = get_scenario(scenario_name, params)
    run = run_scenario(scenario)
    bank = EstimatorBank(scenario.nominal_params)
    est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    reference = None
    if scenario.true_params.sensor.reference_clutch:       # a torque sensor (§9)
        reference = ReferenceSensor(scenario.true_params.sensor).measure_all(run.clutch_torque)
        run.reference_clutch = reference
    series = EstimateSeries(run.t - run.t[0], run.theta_m, run.omega_m, run.u_volts,
                            est.rise_load, est.pi_load, est.rise_clutch, est.pi_clutch,
                            run.tau_load, run.clutch_torque, run.normal_force,
                            **fused_fields(est, scenario.nominal_params, run.clutch_torque,
                                           run.normal_force, run.kiss_point, reference))
    return scenario, run, est, series
