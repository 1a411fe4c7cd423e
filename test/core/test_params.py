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


@pytest.mark.parametrize("mutate, key, fragment", [
    # absurd values: refused at validation, naming the key (issue 8 items 6-7)
    (lambda s: s["observer"].update(gamma0=1e300), "observer.gamma0", "1e+300"),
    # gamma0 Ts = 5 at Ts = 1 ms: beyond the explicit-Euler limit 2
    (lambda s: s["observer"].update(gamma0=5000.0), "observer.gamma0", "below 2"),
    (lambda s: s["observer"].update(rise_k1=3.0e6), "observer.rise_k1", "rise_k1 Ts^2"),
    (lambda s: s["scenario"].update(duration=1e7), "scenario.duration", "86400000"),
    (lambda s: s["sensor"].update(noise_seed=-1), "sensor.noise_seed", "-1"),
    (lambda s: s["plant"].update(Jm=1e-300), "plant.Jm", "1e-300"),
    (lambda s: s["plant"].update(alpha_wedge=1.6), "plant.alpha_wedge", "1.6"),
    # inside the magnitude window, but the simulated rig would diverge to NaN at 10 kHz
    (lambda s: s["plant"].update(Jm=1e-9), "plant.Jm", "internal_rate_hz to at least"),
    (lambda s: s["plant"].update(Lm=1e-9), "plant.Lm", "Rm/Lm"),
    (lambda s: s["sensor"].update(encoder_counts=0), "sensor.encoder_counts", "0"),
    (lambda s: s["plant"].update(Rm=True), "plant.Rm", "True"),
    (lambda s: s["observer"].update(friction_model=1), "observer.friction_model", "1"),
])
def test_absurd_values_refused_naming_the_key(tmp_path, mutate, key, fragment):
    path = _write(tmp_path, mutate)
    with pytest.raises(ParamError) as exc:
        load_params(path)
    msg = str(exc.value)
    assert msg.startswith(key) and fragment in msg and "\n" not in msg, msg


def test_integers_are_doubles_and_ros_style_numbers(tmp_path):
    text = load_params.__globals__["default_params_file"]().read_text()
    text = text.replace("Rm: 0.35 ", "Rm: 1 ").replace("gamma0: 100.0 ", "gamma0: 1e2 ")
    text = text.replace("rise_k1: 29000.0 ", "rise_k1: 2.9e4 ")
    path = tmp_path / "ints.yaml"
    path.write_text(text)
    p = load_params(path)
    assert type(p.plant.Rm) is float and p.plant.Rm == 1.0
    assert p.observer.gamma0 == 100.0 and p.observer.rise_k1 == 29000.0
    assert type(p.sensor.encoder_counts) is int


def test_binary_file_names_the_file(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\x7fELF\x02\x01\x01\x00\x00\x00\xff\xfe")
    with pytest.raises(ParamError) as exc:
        load_params(path)
    assert str(exc.value).startswith(str(path)) and "not a text file" in str(exc.value)


def test_a_group_whose_fields_all_have_defaults_may_be_left_out(monkeypatch):
    """The mechanism new optional groups (e.g. ``fusion``) use: a missing group is
    filled with its dataclass defaults; a present one is validated as any other."""
    from dataclasses import dataclass

    from seca_ros import params as P

    @dataclass(frozen=True)
    class Extra:
        gain: float = P.rule_field(doc="a gain", unit="1/s", default=3.0)
        mode: str = P.rule_field(P.CHOICE, ("a", "b"), doc="a mode", default="a")

    section = yaml.safe_load(P.default_params_file().read_text())["/**"]["ros__parameters"]
    monkeypatch.setitem(P.GROUPS, "extra", Extra)
    built = {g: P._build_group(g, cls, section[g]) if g in section else cls()
             for g, cls in P.GROUPS.items()}
    assert built["extra"] == Extra()
    # params_from_dict fills the missing group (SecaParams itself has no "extra" field,
    # so check the group builder and the defaults path it takes)
    assert P._all_defaults(Extra) and not P._all_defaults(P.PlantParams)
    with pytest.raises(ParamError, match=r"^extra\.gain: must be positive, got -1"):
        P._build_group("extra", Extra, {"gain": -1})
    assert P._build_group("extra", Extra, {"gain": 2}).gain == 2.0


def test_cli_bad_input_one_line_exit_2_and_bug_propagates(monkeypatch, capsys):
    """The dispatcher decides by the error class alone: a SecaError is one line and
    exit 2; anything else is not caught (Python prints its traceback, exit 1)."""
    import argparse

    from seca_ros import cli
    from seca_ros.errors import OutputDirError

    def parser_running(run):
        parser = argparse.ArgumentParser(prog="seca")
        parser.set_defaults(_run=run)
        return parser

    def bad_input(_args):
        raise OutputDirError("out/: holds a report; --overwrite replaces it\nsecond line")

    def bug(_args):
        raise KeyError("a bug of ours")

    monkeypatch.setattr(cli, "build_parser", lambda only=None: parser_running(bad_input))
    assert cli.main([]) == 2
    assert capsys.readouterr().err == "seca: error: out/: holds a report; --overwrite replaces it\n"
    monkeypatch.setattr(cli, "build_parser", lambda only=None: parser_running(bug))
    with pytest.raises(KeyError):
        cli.main([])


def test_cli_real_bad_inputs_are_one_line(tmp_path):
    """A binary params file and an unknown scenario through the real ``seca`` process."""
    for argv in (["simulate", "--params", sys.executable, "--out", str(tmp_path / "o"),
                  "--no-bag"],
                 ["simulate", "--scenario", "nope", "--out", str(tmp_path / "o"), "--no-bag"]):
        r = subprocess.run([sys.executable, "-m", "seca_ros.cli", *argv], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("seca: error: "), r.stderr
