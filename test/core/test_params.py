"""Parameter loading: the shipped file loads; every kind of bad value is a one-line
error naming the key and the value."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from seca_ros.params import ParamError, load_params


def _write(tmp_path, mutate):
    doc = yaml.safe_load((load_params.__globals__["default_params_file"]()).read_text())
    mutate(doc["/**"]["ros__parameters"])
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_shipped_file_loads_with_the_reference_rig():
    p = load_params()
    assert p.plant.beta == pytest.approx(0.051987, abs=2e-6)
    assert p.plant.xi() == pytest.approx(0.021987, abs=2e-6)
    assert p.plant.J_bar == pytest.approx(5.0133e-5, rel=1e-4)
    assert p.plant.p == pytest.approx(0.142857, rel=1e-5)
    assert p.plant.q == pytest.approx(0.0071429, rel=1e-4)
    assert p.plant.Ng * p.plant.x_kiss / p.plant.beta == pytest.approx(8.656, abs=1e-3)


@pytest.mark.parametrize("mutate, key, fragment", [
    (lambda s: s["plant"].pop("Rm"), "plant.Rm", "missing"),
    (lambda s: s["plant"].update(Rm=-0.35), "plant.Rm", "-0.35"),
    (lambda s: s["plant"].update(Jm=0.0), "plant.Jm", "0.0"),
    (lambda s: s["plant"].update(kt=float("nan")), "plant.kt", "nan"),
    (lambda s: s["plant"].update(ka=float("inf")), "plant.ka", "inf"),
    (lambda s: s["plant"].update(Rm="abc"), "plant.Rm", "abc"),
    (lambda s: s["observer"].update(gamma_zero=100.0), "observer.gamma_zero", "unknown"),
    (lambda s: s["sensor"].update(encoder_counts=4096.5), "sensor.encoder_counts", "4096.5"),
    # beta = 0.052 m, Rc = 0.1 m: mu_max 0.6 self-locks (xi < 0).
    (lambda s: s["plant"].update(mu_max=0.6), "plant.mu_max", "self-locking"),
    (lambda s: s["plant"].update(mu=0.45), "plant.mu", "outside"),
])
def test_bad_values_name_the_key(tmp_path, mutate, key, fragment):
    path = _write(tmp_path, mutate)
    with pytest.raises(ParamError) as exc:
        load_params(path)
    msg = str(exc.value)
    assert msg.startswith(key) and fragment in msg and "\n" not in msg


def test_missing_file_and_not_a_param_file(tmp_path):
    with pytest.raises(ParamError, match="cannot read"):
        load_params(tmp_path / "nope.yaml")
    (tmp_path / "x.yaml").write_text("a: 1\n")
    with pytest.raises(ParamError, match="/\\*\\*"):
        load_params(tmp_path / "x.yaml")


def test_cli_bad_param_file_is_one_line_error(tmp_path):
    path = _write(tmp_path, lambda s: s["plant"].update(Lm=-1.0))
    r = subprocess.run([sys.executable, "-m", "seca_ros.cli", "simulate", "--params", str(path),
                        "--out", str(tmp_path / "o"), "--no-bag"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "plant.Lm" in lines[0] and "-1.0" in lines[0]
    assert "Traceback" not in r.stderr
