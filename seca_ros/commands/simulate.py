"""``seca simulate``: the physics and both estimators in one process, no ROS."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from seca_ros import outdir
from seca_ros.estimation.observers import theorem1_check
from seca_ros.io.session import write_run_bag
from seca_ros.params import load_params
from seca_ros.pipeline.simulate import simulate
from seca_ros.report.background import BackgroundFigure
from seca_ros.report.metrics import ReportMeta, ramp_lag
from seca_ros.report.report import write_report
from seca_ros.report.tables import print_summary
from seca_ros.scenario.scenarios import SCENARIO_NAMES, get_scenario

HELP = "run a scenario on the embedded simulator without ROS and write the report files"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/simulate", help="report directory (default %(default)s)")
    p.add_argument("--scenario", default="nominal",
                   help=f"scenario name: {', '.join(SCENARIO_NAMES)} (default %(default)s)")
    p.add_argument("--params", action="append", default=None, metavar="FILE",
                   help="parameter file (default: the shipped one); repeatable: later files "
                        "override earlier ones key by key")
    p.add_argument("--no-bag", action="store_true", help="do not write bag/")
    outdir.add_overwrite_argument(p)


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    out = Path(args.out)
    figure = BackgroundFigure().start()         # first: it imports matplotlib meanwhile
    try:
        # Checked before the run; with --overwrite a stale bag/ goes even with --no-bag, so
        # a report never sits beside the bag of another run.
        get_scenario(args.scenario, load_params(args.params))   # bad input: before any work
        out = outdir.prepare(out, args.overwrite, writes_bag=True)   # links resolved once
        scenario, sim, est, series = simulate(args.scenario, args.params)
        meta = ReportMeta(scenario.name, scenario.t_contact, scenario.t_engaged)
        metrics = write_report(out, series, meta, figure=figure)
        if not args.no_bag:
            # Stamps t0 + k Ts on the wall clock, as plant_sim stamps them live.
            t0_ns = (time.time_ns() // 1_000_000) * 1_000_000
            write_run_bag(out / "bag", sim.stamps_ns + t0_ns, sim, est)
    except BaseException:
        figure.abandon()          # bad input is told now, not after matplotlib's import
        raise
    figure.wait()                 # estimates.png is complete before the summary says so
    th1 = theorem1_check(sim.t, sim.tau_load, scenario.nominal_params.plant,
                         scenario.nominal_params.observer.rise_k1,
                         scenario.nominal_params.observer.rise_alpha)
    lag = ramp_lag(series, metrics["contact_time_s"])
    lines = [
        f"peak current {np.max(np.abs(sim.current)):.2f} A, peak |u| "
        f"{np.max(np.abs(sim.u_applied)):.2f} V, final tau_L {sim.tau_load[-1]:.4f} N m, "
        f"final Tc {sim.clutch_torque[-1]:.1f} N m",
        f"ramp lag, mean load error over [tc+0.05, tc+0.5] s: RISE {lag['rise']:+.4f}, "
        f"PI {lag['pi']:+.4f} N m",
        f"Theorem 1 (K1 > rho1 + rho2/alpha): K1 = {th1['k1']:.3g}; raw rho1 = "
        f"{th1['rho1_raw']:.3g}, rho2 = {th1['rho2_raw']:.3g} -> "
        f"{'satisfied' if th1['satisfied_raw'] else 'NOT satisfied'}; band-limited rho1 = "
        f"{th1['rho1_band']:.3g}, rho2 = {th1['rho2_band']:.3g} -> "
        f"{'satisfied' if th1['satisfied_band'] else 'NOT satisfied'}",
        f"wrote {out}/estimates.csv, estimates.png, metrics.json"
        + ("" if args.no_bag else ", bag/") + f" in {time.perf_counter() - t_start:.2f} s",
    ]
    print_summary(metrics, lines)
    return 0
