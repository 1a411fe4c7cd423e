"""``seca calibrate`` (SECA_MODEL.md §9): the pack table from a run with a torque sensor.

The plant's pack is 5 % softer than the configured one (the configured kp is the plant's
/ 0.95). Calibrated on the ``slow`` profile, evaluated on ``nominal``: the implied kp is
the plant's, and the calibrated band is narrow and still covers the truth."""

from __future__ import annotations

import json
import re

import pytest
import yaml

from seca_ros.cli import main
from seca_ros.params import default_params_file, load_params

KP_PLANT = 5.0e6
PACKS = {"soft": 0.95, "stiff": 1.05}      # the plant's pack against the configured one


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    text = default_params_file().read_text()
    for name, f in PACKS.items():
        off, n = re.subn(r"(\n\s+kp:\s*)[0-9.e+]+", lambda m, f=f: m.group(1)
                         + repr(KP_PLANT / f), text, count=1)
        assert n == 1
        (d / f"{name}.yaml").write_text(off)
    (d / "ref.yaml").write_text("/**:\n  ros__parameters:\n    sensor:\n"
                                "      reference_clutch: true\n")
    base = str(default_params_file())
    assert main(["simulate", "--scenario", "slow", "--out", str(d / "calrun"), "--params",
                 base, "--params", str(d / "ref.yaml")]) == 0
    assert main(["simulate", "--out", str(d / "eval")]) == 0
    return d


@pytest.mark.parametrize("pack", list(PACKS))
def test_calibrate_then_analyze(rig, capsys, pack):
    d = rig
    out = d / f"cal_{pack}.yaml"
    rig_file = d / f"{pack}.yaml"
    assert main(["calibrate", str(d / "calrun" / "bag"), "--params", str(rig_file),
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    implied = float(re.search(r"implied kp ([0-9.e+]+)", printed).group(1))
    assert abs(implied / KP_PLANT - 1.0) < 0.01           # the plant's pack, not the file's
    frag = yaml.safe_load(out.read_text())["/**"]["ros__parameters"]["fusion"]
    assert frag["pack_model"] == "table" and 0.0 < frag["pack_tolerance"] < 0.02
    layered = load_params([rig_file, out])               # key by key on top of the rig's
    assert layered.fusion.pack_model == "table" and layered.plant.kp == KP_PLANT / PACKS[pack]
    metrics = {}
    for name, params in (("before", [str(rig_file)]), ("after", [str(rig_file), str(out)])):
        args = ["analyze", str(d / "eval" / "bag"), "--out", str(d / f"{pack}_{name}"),
                "--scenario", "nominal", "--overwrite"]
        for p in params:
            args += ["--params", p]
        assert main(args) == 0
        metrics[name] = json.loads((d / f"{pack}_{name}" / "metrics.json").read_text())
    tc_final = 198.7
    rms = {k: m["estimators"]["fused"]["clutch_torque"]["engaged"]["rms"]
           for k, m in metrics.items()}
    sigma = {k: m["fusion"]["sigma_engaged_mean"] for k, m in metrics.items()}
    assert rms["before"] > 0.07 * tc_final               # the 5 % pack error: 8-9 %
    assert rms["after"] <= 0.02 * tc_final                # the target
    assert sigma["after"] <= 0.025 * tc_final < sigma["before"]
    assert metrics["after"]["fusion"]["coverage_2sigma"] >= 0.90
    assert metrics["before"]["fusion"]["coverage_2sigma"] >= 0.90


def test_calibrate_refusals(rig, capsys):
    d = rig
    # a bag without the reference: one line, exit 2
    assert main(["calibrate", str(d / "eval" / "bag"), "--out", str(d / "x.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/seca/reference/clutch" in err[0]
    assert not (d / "x.yaml").exists()
    # an existing --out without --overwrite
    (d / "y.yaml").write_text("keep\n")
    assert main(["calibrate", str(d / "calrun" / "bag"), "--out", str(d / "y.yaml")]) == 2
    assert (d / "y.yaml").read_text() == "keep\n"
    assert main(["calibrate", str(d / "calrun" / "bag"), "--out", str(d / "y.yaml"),
                 "--overwrite"]) == 0
    assert "pack_travel" in (d / "y.yaml").read_text()
    # too little travel: the slip covers less than fusion.fit_travel asks for (here 5 cm)
    (d / "far.yaml").write_text("/**:\n  ros__parameters:\n    fusion:\n"
                                "      fit_travel: 0.05\n")
    capsys.readouterr()
    assert main(["calibrate", str(d / "calrun" / "bag"), "--params", str(default_params_file()),
                 "--params", str(d / "far.yaml"), "--out", str(d / "z.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "too little pack travel" in err[0] and not (d / "z.yaml").exists()


def test_analyze_reads_the_reference_column(rig):
    """``reference_clutch``: torque.z of /seca/reference/clutch stamped like the sample
    (truth plus the sensor's 0.5 N m rms), empty in a bag without it."""
    import numpy as np

    from seca_ros.report.metrics import CSV_COLUMNS

    d = rig
    col = CSV_COLUMNS.index("reference_clutch")
    assert CSV_COLUMNS[-2:] == ("fused_clutch_sigma", "reference_clutch")
    got = {}
    for name in ("calrun", "eval"):
        assert main(["analyze", str(d / name / "bag"), "--out", str(d / f"ref_{name}"),
                     "--overwrite"]) == 0
        got[name] = np.genfromtxt(d / f"ref_{name}" / "estimates.csv", delimiter=",",
                                  skip_header=1)
    ref = got["calrun"][:, col]
    noise = ref - got["calrun"][:, CSV_COLUMNS.index("truth_clutch")]
    assert np.all(np.isfinite(ref)) and 0.45 < float(np.std(noise)) < 0.55
    assert np.all(np.isnan(got["eval"][:, col]))
    # σ beside T̂c: 0 while open, positive while closed
    sig = got["eval"][:, CSV_COLUMNS.index("fused_clutch_sigma")]
    tc = got["eval"][:, CSV_COLUMNS.index("fused_clutch")]
    assert np.all(tc[sig == 0.0] == 0.0) and np.all(sig[tc > 0.0] > 0.0)
    assert np.count_nonzero(sig == 0.0) > 600          # open before contact (0.7 s)
