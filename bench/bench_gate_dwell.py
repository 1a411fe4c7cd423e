"""The contact gate after long open dwells (issue 18, `endurance`; SECA_MODEL.md §8).

Claim: whatever the open dwell before an approach (0.5-10 s), the fused estimator's gate
opens after the disks touch (within 50 ms) and every touch-point fit is accepted, while
the fused observer's τ̂L wanders at rest inside the motor's static band by several gate
thresholds (the mechanism of §8). Per engagement of the `endurance` generator (default 12
cycles: the long dwells of its second half): the dwell, τ̂L − τL at its end (standstill)
and in the last 0.1 s before contact (forward sliding), the gate's opening against the
true contact, the fit's outcome, the engaged RMS of T̂c; then the trace of the engagement
after the longest dwell, every 20 ms.

    .venv/bin/python bench/bench_gate_dwell.py [--cycles N]
"""

from __future__ import annotations

import argparse

import numpy as np

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.estimation.fusion import EV_KISS_ACCEPTED, EV_KISS_PENDING
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import ENDURANCE, ENDURANCE_MU_COLD, described
from seca_ros.scenario.schedule import cycle_windows

FIT = {EV_KISS_ACCEPTED: "accepted", EV_KISS_PENDING: "pending"}


def edges(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and ends (exclusive) of the runs of True."""
    m = mask.astype(int)
    return (np.flatnonzero(np.diff(np.r_[0, m]) == 1),
            np.flatnonzero(np.diff(np.r_[m, 0]) == -1) + 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=12)
    args = ap.parse_args()
    p = load_params()
    nominal = p.with_group("scenario", **dict(ENDURANCE, cycles=args.cycles))
    sc = described("endurance_short", "", nominal.with_group("plant", mu=ENDURANCE_MU_COLD),
                   nominal)
    run = run_scenario(sc)
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    t, fn, tc = run.t, run.normal_force, run.clutch_torque
    ts = sc.sample_period
    err_load = est.fused_load - run.tau_load
    starts, stops = edges(fn > 0)
    opens, _ = edges(est.gate > 0)
    windows = cycle_windows(sc.profile())
    print(f"{len(starts)} engagements, {len(opens)} gate openings, fits accepted/rejected "
          f"{bank.kiss_fits[0]}/{bank.kiss_fits[1]}")
    print("| # | dwell [s] | τ̂L − τL at rest [mN·m] | sliding, 0.1 s before contact "
          "[mN·m] | gate − contact [ms] | fit | engaged RMS [% peak] |")
    print("|---|---|---|---|---|---|---|")
    longest, worst_dwell = 0, -1.0
    late = []
    for i, (a, b) in enumerate(zip(starts, stops, strict=True)):
        # the open dwell before this approach: from the last release's end to its start
        dwell = sc.timings[i - 1].dwell if i else windows[0][0]
        first_move = int(round(windows[i][0] / ts))
        at_rest = 1e3 * float(np.mean(err_load[max(first_move - 100, 0):first_move + 1]))
        sliding = 1e3 * float(np.mean(err_load[a - 100:a]))
        near = opens[(opens > first_move) & (opens < b)]
        gate_ms = [1e3 * (t[k] - t[a]) for k in near]
        late.extend(gate_ms)
        ev = est.fit_event[a:b]
        fit = ", ".join(FIT.get(int(e), "rejected") for e in ev[ev > 0]) or "none"
        seg = tc[a:b]
        eng = seg >= 0.9 * seg.max()
        pct = 100.0 * float(np.sqrt(np.mean((est.fused_clutch[a:b] - seg)[eng] ** 2))) / seg.max()
        print(f"| {i} | {dwell:.2f} | {at_rest:+.1f} | {sliding:+.1f} | "
              f"{', '.join(f'{x:+.0f}' for x in gate_ms) or '-'} | {fit} | {pct:.2f} |")
        if i and dwell > worst_dwell:
            longest, worst_dwell = i, dwell
    print(f"gate opening after contact: {min(late):+.0f} to {max(late):+.0f} ms "
          f"(target: 0 to +50 ms)")
    a = starts[longest]
    k = int(round(windows[longest][0] / ts))
    print(f"\nengagement {longest} after the longest dwell ({worst_dwell:.2f} s), every 20 ms "
          f"from 0.2 s before the motion to 0.1 s after the contact:")
    print("| t [s] | ωm [rad/s] | τ̂L − τL [mN·m] | gate | true Fn [N] |")
    print("|---|---|---|---|---|")
    for j in range(k - 200, a + 101, 20):
        print(f"| {t[j]:.3f} | {run.omega_m[j]:.2f} | {1e3 * err_load[j]:+.1f} | "
              f"{int(est.gate[j])} | {fn[j]:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
