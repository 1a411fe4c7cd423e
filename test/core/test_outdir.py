"""Output folders (INTERFACES.md): an --out holding seca's report files or a bag is
refused with one line unless --overwrite, which replaces only what seca writes there;
a user's own files always survive. Every command: simulate, analyze (single and
campaign), demo, can-decode."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from seca_ros.io.bag import BagReader
from seca_ros.report import outdir

NOTE = "the rig engineer's notes\n"


# As the `seca` console script runs it: `python -m seca_ros.cli` would make the CLI
# module __main__, and a CommandError raised by a command (seca_ros.cli.CommandError)
# would then not be the class the CLI catches.
_MAIN = "import sys; from seca_ros.cli import main; sys.exit(main())"


def seca(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _MAIN, *args], capture_output=True,
                          text=True, timeout=timeout)


def _refused(r: subprocess.CompletedProcess, fragment: str = "--overwrite") -> None:
    assert r.returncode == 2, r.stderr + r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("seca: error: --out"), r.stderr
    assert "already" in lines[0] and fragment in lines[0] and "Traceback" not in r.stderr


def _snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _motor_samples(bag: Path) -> int:
    return BagReader(bag).topics["/seca/motor/state"].count


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    """A simulate output with a user's note beside it and inside bag/."""
    out = tmp_path_factory.mktemp("sim") / "out"
    r = seca("simulate", "--out", str(out), "--scenario", "nominal")
    assert r.returncode == 0, r.stderr
    (out / "notes.txt").write_text(NOTE)
    return out


def test_simulate_refuses_then_overwrites_only_its_files(tmp_path):
    out = tmp_path / "out"
    assert seca("simulate", "--out", str(out)).returncode == 0
    (out / "notes.txt").write_text(NOTE)
    (out / "mine").mkdir()
    (out / "mine" / "data.csv").write_text("1,2\n")
    (out / "bag" / "README").write_text("my bag notes\n")
    before = _snapshot(out)
    _refused(seca("simulate", "--out", str(out), "--scenario", "mu_high"))
    assert _snapshot(out) == before                                 # nothing touched
    r = seca("simulate", "--out", str(out), "--scenario", "mu_high", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "metrics.json").read_text())["scenario"] == "mu_high"
    assert (out / "notes.txt").read_text() == NOTE
    assert (out / "mine" / "data.csv").read_text() == "1,2\n"
    assert (out / "bag" / "README").read_text() == "my bag notes\n"
    assert _motor_samples(out / "bag") == 2500
    assert len(list((out / "bag").glob("*.mcap"))) == 1              # the old file went


def test_simulate_no_bag_overwrite_removes_the_stale_bag(tmp_path):
    out = tmp_path / "out"
    assert seca("simulate", "--out", str(out)).returncode == 0
    (out / "notes.txt").write_text(NOTE)
    r = seca("simulate", "--out", str(out), "--scenario", "mu_low", "--no-bag", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert not (out / "bag").exists()          # a report never beside another run's bag
    assert json.loads((out / "metrics.json").read_text())["scenario"] == "mu_low"
    assert (out / "notes.txt").read_text() == NOTE


def test_analyze_into_its_own_input_folder_keeps_the_bag(sim_dir):
    bag_before = _snapshot(sim_dir / "bag")
    _refused(seca("analyze", str(sim_dir / "bag"), "--out", str(sim_dir)))
    r = seca("analyze", str(sim_dir / "bag"), "--out", str(sim_dir), "--overwrite",
             "--format", "parquet")
    assert r.returncode == 0, r.stderr
    assert _snapshot(sim_dir / "bag") == bag_before                 # the input, untouched
    assert (sim_dir / "notes.txt").read_text() == NOTE
    assert (sim_dir / "estimates.parquet").is_file()
    assert not (sim_dir / "estimates.csv").exists()                 # no stale CSV beside it
    assert json.loads((sim_dir / "metrics.json").read_text())["scenario"] is None


def test_analyze_refuses_a_folder_holding_a_bag(sim_dir, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "rec.mcap").write_bytes((next((sim_dir / "bag").glob("*.mcap"))).read_bytes())
    _refused(seca("analyze", str(sim_dir / "bag"), "--out", str(out)))
    r = seca("analyze", str(sim_dir / "bag"), "--out", str(out), "--overwrite")
    assert r.returncode == 0, r.stderr
    assert (out / "rec.mcap").read_bytes() == next((sim_dir / "bag").glob("*.mcap")).read_bytes()


def test_campaign_refuses_then_replaces_its_files_and_per_bag_folders(sim_dir, tmp_path):
    runs = tmp_path / "runs"
    for name in ("a", "b"):
        (runs / name).mkdir(parents=True)
        for f in (sim_dir / "bag").iterdir():
            if f.suffix == ".mcap" or f.name == "metadata.yaml":
                (runs / name / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "camp"
    r = seca("analyze", str(runs), "--out", str(out), "--per-bag", "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (out / "bags").iterdir()) == ["0_a", "1_b"]
    (out / "notes.txt").write_text(NOTE)
    (out / "bags" / "mine").mkdir()
    (out / "bags" / "mine" / "keep.txt").write_text(NOTE)
    (out / "bags" / "0_a" / "keep.txt").write_text(NOTE)
    before = _snapshot(out)
    _refused(seca("analyze", str(runs), "--out", str(out)))
    assert _snapshot(out) == before
    r = seca("analyze", str(runs / "b"), str(runs / "a"), "--out", str(out), "--overwrite",
             "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert (out / "campaign.csv").read_text().count("\n") == 3     # header + 2 bags
    assert (out / "notes.txt").read_text() == NOTE
    assert (out / "bags" / "mine" / "keep.txt").read_text() == NOTE
    assert (out / "bags" / "0_a" / "keep.txt").read_text() == NOTE
    # the old per-bag reports are gone (this run had no --per-bag), the user's files not
    assert not (out / "bags" / "0_a" / "metrics.json").exists()
    assert not (out / "bags" / "1_b").exists()


def test_demo_refuses_before_starting_anything(sim_dir):
    before = _snapshot(sim_dir)
    _refused(seca("demo", "--out", str(sim_dir), timeout=60))
    assert _snapshot(sim_dir) == before
    assert not (sim_dir / "logs").exists()                          # no node was started


def _candump(path: Path, n: int = 50) -> None:
    from seca_ros.io.can_codec import MotorCodec

    codec = MotorCodec()
    lines = []
    for k in range(n):
        t = 1_700_000_000.0 + k * 1e-3
        lines.append(f"({t:.6f}) can0 181#{codec.encode_encoder(k * 3, k % 256).hex().upper()}\n")
        lines.append(f"({t + 1e-4:.6f}) can0 281#"
                     f"{codec.encode_voltage(1.0, 0.5, k % 256).hex().upper()}\n")
    path.write_text("".join(lines))


def test_can_decode_refuses_then_overwrites_only_the_bag_files(tmp_path):
    log = tmp_path / "drive.log"
    _candump(log, 50)
    out = tmp_path / "bag"
    r = seca("can-decode", str(log), "--out", str(out))
    assert r.returncode == 0, r.stderr
    (out / "README").write_text(NOTE)
    before = _snapshot(out)
    r = seca("can-decode", str(log), "--out", str(out))
    assert r.returncode == 2 and "already exists as a bag" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert _snapshot(out) == before
    _candump(log, 80)
    r = seca("can-decode", str(log), "--out", str(out), "--overwrite")
    assert r.returncode == 0, r.stderr
    assert _motor_samples(out) == 80
    assert (out / "README").read_text() == NOTE


def test_prepare_rules(tmp_path):
    fresh = outdir.prepare(tmp_path / "a" / "b", overwrite=False)
    assert fresh.is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(outdir.OutputExistsError, match="is a file"):
        outdir.prepare(tmp_path / "file", overwrite=True)
    d = tmp_path / "d"
    d.mkdir()
    (d / "notes.txt").write_text(NOTE)
    outdir.prepare(d, overwrite=False)                  # only a user's file: not refused
    (d / "metrics.json").write_text("{}")
    with pytest.raises(outdir.OutputExistsError, match="metrics.json"):
        outdir.prepare(d, overwrite=False)
    (d / "bag").mkdir()
    (d / "bag" / "metadata.yaml").write_text("x")
    (d / "bag" / "bag_0.mcap").write_bytes(b"")
    outdir.prepare(d, overwrite=True)                   # analyze: writes no bag, keeps it
    assert (d / "bag" / "bag_0.mcap").exists() and not (d / "metrics.json").exists()
    outdir.prepare(d, overwrite=True, writes_bag=True)  # simulate/demo: the bag goes
    assert not (d / "bag").exists() and (d / "notes.txt").read_text() == NOTE
    from seca_ros.errors import OutputDirError, SecaError

    # bad input of the one error tree: the CLI prints one line, exit 2
    assert issubclass(outdir.OutputExistsError, OutputDirError)
    assert issubclass(outdir.OutputExistsError, SecaError)


@pytest.mark.parametrize("under", ["a_file", "/proc"])
def test_an_out_that_cannot_be_created_is_one_line(tmp_path, under):
    parent = tmp_path / under if under == "a_file" else Path(under)
    if under == "a_file":
        parent.write_text("not a folder\n")
    for cmd in (("simulate", "--no-bag"), ("analyze", str(tmp_path / "missing.mcap"))):
        r = seca(*cmd, "--out", str(parent / "out"))
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("seca: error:"), r.stderr
        assert "Traceback" not in r.stderr
    r = seca("simulate", "--no-bag", "--out", str(parent / "out"))
    assert "cannot create it" in r.stderr
