"""``seca simulate``: the physics and both estimators in one process, no ROS."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from seca_ros import outdir
from seca_ros.params import load_params
from seca_ros.pipeline.simulate import THEOREM1_SPAN_S, simulate_report
from seca_ros.report.background import BackgroundFigure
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
        scenario = get_scenario(args.scenario, load_params(args.params))   # bad input first
        out = outdir.prepare(out, args.overwrite, writes_bag=True)   # links resolved once
        # Stamps t0 + k Ts on the wall clock, as plant_sim stamps them live.
        t0_ns = None if args.no_bag else (time.time_ns() // 1_000_000) * 1_000_000
        sim = simulate_report(scenario, out, bag_t0_ns=t0_ns, figure=figure)
    except BaseException:
        figure.abandon()          # bad input is told now, not after matplotlib's import
        raise
    figure.wait()                 # estimates.png is complete before the summary says so
    th1, lag = sim.theorem1, sim.ramp_lag
    span = ("" if scenario.n_samples * scenario.sample_period <= THEOREM1_SPAN_S
            else f" (first {THEOREM1_SPAN_S:g} s)")
    lines = [
        f"peak current {sim.peak_current:.2f} A, peak |u| {sim.peak_u:.2f} V, final tau_L "
        f"{sim.final_tau_load:.4f} N m, final Tc {sim.final_clutch_torque:.1f} N m",
        f"ramp lag, mean load error over [tc+0.05, tc+0.5] s: RISE {_f(lag['rise'])}, "
        f"PI {_f(lag['pi'])} N m",
        f"Theorem 1 (K1 > rho1 + rho2/alpha){span}: K1 = {th1['k1']:.3g}; raw rho1 = "
        f"{th1['rho1_raw']:.3g}, rho2 = {th1['rho2_raw']:.3g} -> "
        f"{'satisfied' if th1['satisfied_raw'] else 'NOT satisfied'}; band-limited rho1 = "
        f"{th1['rho1_band']:.3g}, rho2 = {th1['rho2_band']:.3g} -> "
        f"{'satisfied' if th1['satisfied_band'] else 'NOT satisfied'}",
        f"wrote {out}/estimates.csv, estimates.png, metrics.json"
        + ("" if args.no_bag else ", bag/") + f" in {time.perf_counter() - t_start:.2f} s",
    ]
    print_summary(sim.metrics, lines)
    return 0


def _f(x: float | None) -> str:
    return "n/a" if x is None else f"{x:+.4f}"
