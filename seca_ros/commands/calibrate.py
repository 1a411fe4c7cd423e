"""``seca calibrate BAG [BAG ...] --out FILE``: the pack characteristic from a measured
clutch torque (SECA_MODEL.md §9), without knowing μ: the slip points and the table's fit
are :mod:`seca_ros.pipeline.calibrate`'s (the plate balance (10) there); this command
checks the travel covered, validates the fragment on top of the parameters, writes it
and prints the fit."""

from __future__ import annotations

import argparse
from dataclasses import asdict

import numpy as np
import yaml

from seca_ros import outdir
from seca_ros import topics as T
from seca_ros.params import GROUPS, load_params, params_from_dict
from seca_ros.physics.wedge import pack_force
from seca_ros.pipeline.calibrate import MIN_POINTS, CalibrationError, fit_table, slip_points

HELP = "fit the pack characteristic from bags with a measured clutch torque (SECA_MODEL §9)"
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", nargs="+", metavar="BAG", help="bags holding the reference torque")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="the ROS 2 parameter file fragment to write")
    p.add_argument("--reference-topic", default=T.REFERENCE_CLUTCH, metavar="T",
                   help="measured clutch torque, WrenchStamped torque.z (%(default)s)")
    p.add_argument("--params", action="append", default=None, metavar="FILE",
                   help="parameter file (default: the shipped one); repeatable: later files "
                        "override earlier ones key by key")
    outdir.add_overwrite_argument(p)


def run(args: argparse.Namespace) -> int:
    params = load_params(args.params)
    # a link or a folder at --out is refused, an existing file unless --overwrite
    out = outdir.check_output_file(args.out, args.overwrite)
    pens, fns = [], []
    for bag in args.bag:
        p, f = slip_points(bag, params, args.reference_topic)
        pens.append(p)
        fns.append(f)
    pen, fn = np.concatenate(pens), np.concatenate(fns)
    need = params.fusion.fit_travel
    if len(pen) < MIN_POINTS or float(pen.max()) < need:
        raise CalibrationError(f"too little pack travel covered in slip: "
                               f"{1e3 * float(pen.max(initial=0.0)):.3f} mm over {len(pen)} "
                               f"samples (need {1e3 * need:.3f} mm, {MIN_POINTS} samples)")
    travel, force, se = fit_table(pen, fn)
    fit = np.array([pack_force(x, travel, force) for x in pen])
    residual_n = float(np.sqrt(np.mean((fn - fit) ** 2)))
    # the table's own 1σ, relative, at the knots above a tenth of the peak force: the
    # per-sample scatter is the load estimate's noise, which σ(T̂c) carries apart
    big = force >= 0.1 * float(force[-1])
    tol = float(np.max(se[big] / force[big]))
    kp_implied = float(np.sum(pen * fn) / np.sum(pen * pen))    # F = k pen, least squares
    fusion = {"pack_model": "table",
              "pack_travel": [float(f"{x:.9g}") for x in travel],
              "pack_force": [float(f"{x:.9g}") for x in force],
              "pack_tolerance": float(f"{tol:.6g}"),
              "link_tolerance": 0.0}
    # the fragment on top of these parameters must validate (one line if not)
    merged = {g: dict(v) for g, v in _as_dict(params).items()}
    merged["fusion"].update(fusion)
    params_from_dict(merged)
    text = ("# seca calibrate: the pack over the estimator's own plate travel (SECA_MODEL.md "
            "§9)\n# from " + ", ".join(str(b) for b in args.bag) + "\n"
            + yaml.safe_dump({"/**": {"ros__parameters": {"fusion": fusion}}},
                             sort_keys=False, default_flow_style=None))
    out.parent.mkdir(parents=True, exist_ok=True)
    outdir.write_file_atomically(out, text, overwrite=args.overwrite)
    kp_conf = params.plant.kp
    print(f"pack fit: {len(pen)} slip samples from {len(args.bag)} bag(s), penetration "
          f"0-{1e3 * float(pen.max()):.3f} mm, {len(travel)} table points")
    print(f"residual {residual_n:.1f} N rms; pack_tolerance {tol:.4f} (the table's largest "
          f"relative 1 sigma above 10 % of the peak force)")
    print(f"implied kp {kp_implied:.4g} N/m against the configured {kp_conf:.4g} N/m "
          f"({100.0 * (kp_implied / kp_conf - 1.0):+.2f} %)")
    print(f"wrote {out}")
    return 0


def _as_dict(params) -> dict:
    return {g: asdict(getattr(params, g)) for g in GROUPS}
