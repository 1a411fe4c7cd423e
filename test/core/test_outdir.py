"""Output folders (INTERFACES.md): an --out holding seca's report files or a bag is
refused with one line unless --overwrite, which replaces only what seca writes there;
a user's own files always survive. Every command: simulate, analyze (single and
campaign), demo, can-decode."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from seca_ros import outdir
from seca_ros.io.bag import BagReader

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


# --- symbolic links (issue 16): never removed or written through, refused up front ------

SECA = str(Path(sys.executable).with_name("seca"))


def run_seca(*args: str, timeout: float = 240, **kw) -> tuple[subprocess.CompletedProcess, float]:
    """The console script as a user runs it; (result, seconds)."""
    import time

    t0 = time.perf_counter()
    r = subprocess.run([SECA, *args], capture_output=True, text=True, timeout=timeout, **kw)
    return r, time.perf_counter() - t0


def tree_hash(d: Path) -> dict[str, str]:
    """Every entry under ``d`` without following links: files by content hash, links by
    their target, folders by name; compared before and after, byte for byte."""
    import hashlib

    out = {}
    for root, dirs, files in os.walk(d, followlinks=False):
        for name in (*dirs, *files):
            p = Path(root, name)
            rel = str(p.relative_to(d))
            if p.is_symlink():
                out[rel] = "-> " + os.readlink(p)
            elif p.is_dir():
                out[rel] = "dir"
            else:
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _user_data(tmp_path: Path) -> Path:
    """A user's own folder: bags, notes, a report of theirs."""
    user = tmp_path / "user"
    (user / "bags").mkdir(parents=True)
    (user / "bags" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (user / "bags" / "drive_0.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(4096))
    (user / "notes.txt").write_text(NOTE)
    for f in outdir.REPORT_FILES + outdir.CAMPAIGN_FILES:
        (user / f).write_bytes(os.urandom(64))
    (user / "observer.log").write_text("the user's log\n")
    return user


# (link name in --out, target in the user's folder); every seca output name
LINKS = [
    ("estimates.csv", "estimates.csv"), ("estimates.parquet", "estimates.parquet"),
    ("estimates.png", "estimates.png"), ("metrics.json", "metrics.json"),
    ("campaign.csv", "campaign.csv"), ("engagements.csv", "engagements.csv"),
    ("campaign.png", "campaign.png"),
    ("bag", "bags"), ("bag/bag_0.mcap", "bags/drive_0.mcap"),
    ("bag/metadata.yaml", "bags/metadata.yaml"),
    ("logs", "."), ("logs/observer.log", "observer.log"),
    ("bags", "."), ("bags/0_a", "."), ("bags/0_a/metrics.json", "metrics.json"),
    ("metrics.json", "missing.json"),                   # a dangling link: not created
]


def _plant(out: Path, user: Path, link: str, target: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text("{}") if link != "metrics.json" else None
    p = out / link
    p.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(user / target, p)


def _link_refused(r: subprocess.CompletedProcess, took: float) -> None:
    assert r.returncode == 2, r.stderr + r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("seca: error: --out"), r.stderr
    assert "symbolic link" in lines[0] and len(lines[0].encode()) <= 300
    assert "Traceback" not in r.stderr and took < 30


@pytest.mark.parametrize("link, target", LINKS, ids=[f"{a}->{b}" for a, b in LINKS])
def test_a_link_at_any_seca_name_is_refused_and_nothing_touched(tmp_path, link, target):
    user = _user_data(tmp_path)
    out = tmp_path / "out"
    _plant(out, user, link, target)
    before_user, before_out = tree_hash(user), tree_hash(out)
    for overwrite in ((), ("--overwrite",)):
        r, took = run_seca("simulate", "--out", str(out), *overwrite)
        _link_refused(r, took)
        assert link.split("/")[0] in r.stderr
        assert tree_hash(user) == before_user and tree_hash(out) == before_out
    if not link.startswith("bag/") and link != "bag":   # analyze writes or removes these
        bags = [tmp_path / "x.mcap", tmp_path / "y.mcap"]
        for b in bags:
            b.write_bytes(b"not read: refused before")
        r, took = run_seca("analyze", str(bags[0]), "--out", str(out), "--overwrite")
        _link_refused(r, took)
        r, took = run_seca("analyze", *map(str, bags), "--out", str(out), "--per-bag",
                           "--workers", "1")                             # a campaign
        _link_refused(r, took)
    if link.startswith("logs") or link == "bag":
        r, took = run_seca("demo", "--out", str(out), "--overwrite", timeout=60)
        _link_refused(r, took)
    assert tree_hash(user) == before_user and tree_hash(out) == before_out
    assert not (user / "missing.json").exists()


def test_analyze_leaves_a_linked_bag_folder_alone(sim_dir, tmp_path):
    """analyze neither writes nor removes bag/: a link there is the user's business."""
    user = tmp_path / "user"
    user.mkdir()
    for f in (sim_dir / "bag").iterdir():
        (user / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(user, out / "bag")
    before = tree_hash(user)
    r, _took = run_seca("analyze", str(out / "bag"), "--out", str(out), "--overwrite")
    assert r.returncode == 0, r.stderr
    assert tree_hash(user) == before and (out / "metrics.json").is_file()


def test_out_itself_may_be_a_link(tmp_path):
    real = tmp_path / "disk" / "runs"
    real.mkdir(parents=True)
    (real / "notes.txt").write_text(NOTE)
    os.symlink(tmp_path / "disk", tmp_path / "link")
    r, _took = run_seca("simulate", "--out", str(tmp_path / "link" / "runs"), "--no-bag")
    assert r.returncode == 0, r.stderr
    assert (real / "metrics.json").is_file() and (real / "notes.txt").read_text() == NOTE
    assert not list(real.glob(".*" + outdir.TMP_SUFFIX))


def test_can_decode_refuses_a_link_among_the_bag_files(tmp_path):
    log = tmp_path / "drive.log"
    _candump(log, 20)
    user = _user_data(tmp_path)
    out = tmp_path / "bag"
    out.mkdir()
    os.symlink(user / "bags" / "drive_0.mcap", out / "bag_0.mcap")
    before = tree_hash(user)
    r, took = run_seca("can-decode", str(log), "--out", str(out), "--overwrite")
    _link_refused(r, took)
    assert tree_hash(user) == before and os.path.islink(out / "bag_0.mcap")


def _full_disk(limit_bytes: int):
    """A child whose files cannot grow past ``limit_bytes`` (EFBIG, as a full disk's
    ENOSPC: the write fails, the process goes on)."""
    import resource
    import signal

    def pre() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return pre


@pytest.mark.parametrize("args", [("--no-bag",), ()], ids=["report", "report+bag"])
def test_a_full_disk_leaves_no_partial_or_temporary_file(tmp_path, args):
    # numba's cache filled first (a cold cache is numba's own write, not seca's output)
    assert run_seca("simulate", "--out", str(tmp_path / "warm"), *args)[0].returncode == 0
    out = tmp_path / "out"
    r, _took = run_seca("simulate", "--out", str(out), *args, preexec_fn=_full_disk(60_000))
    assert r.returncode == 2, r.stderr[-3000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-3000:]
    assert len(lines[0].encode()) <= 300
    names = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    assert not [n for n in names if n.endswith((outdir.TMP_SUFFIX, ".tmp"))], names
    # what exists is whole: a CSV of 2,500 rows does not fit, so it is not there at all
    assert "estimates.csv" not in names
    for p in out.rglob("*"):
        if p.is_file() and p.suffix != ".mcap":     # an .mcap is kept readable as written
            assert p.stat().st_size > 0, p


def test_staged_dir_appears_whole_or_not_at_all(tmp_path):
    final = tmp_path / "bags" / "0_a"
    with outdir.staged_dir(final) as staged:
        (staged.path / "metrics.json").write_text("{}")
        assert not final.exists()
    assert (final / "metrics.json").read_text() == "{}"
    with pytest.raises(RuntimeError), outdir.staged_dir(tmp_path / "bags" / "1_b") as staged:
        (staged.path / "metrics.json").write_text("{}")
        raise RuntimeError("the bag failed")
    with outdir.staged_dir(tmp_path / "bags" / "2_c") as staged:
        staged.discard()
    assert sorted(p.name for p in (tmp_path / "bags").iterdir()) == ["0_a"]
    os.symlink(tmp_path, tmp_path / "bags" / "3_d")
    with pytest.raises(outdir.OutputLinkError), outdir.staged_dir(tmp_path / "bags" / "3_d"):
        pass


def test_write_file_atomically_rules(tmp_path):
    target = tmp_path / "fit.yaml"
    outdir.write_file_atomically(target, "a: 1\n", overwrite=False)
    assert target.read_text() == "a: 1\n" and oct(target.stat().st_mode & 0o777) != "0o600"
    with pytest.raises(outdir.OutputExistsError):
        outdir.write_file_atomically(target, "a: 2\n", overwrite=False)
    outdir.write_file_atomically(target, "a: 3\n", overwrite=True)
    assert target.read_text() == "a: 3\n"
    user = tmp_path / "user.yaml"
    user.write_text(NOTE)
    os.symlink(user, tmp_path / "link.yaml")
    with pytest.raises(outdir.OutputLinkError):
        outdir.write_file_atomically(tmp_path / "link.yaml", "x")
    with pytest.raises(outdir.OutputLinkError):
        outdir.check_output_file(tmp_path / "link.yaml", overwrite=True)
    assert user.read_text() == NOTE
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.yaml", "link.yaml", "user.yaml"]


def test_a_full_disk_leaves_no_metadata_tmp_in_a_bag(tmp_path):
    """The issue's case: the bag's metadata.yaml on a full disk left a 0-byte
    metadata.yaml.tmp. Now: an OSError (one line), the old metadata.yaml intact, no
    temporary name left."""
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("old: 1\n")
    code = ("import sys\nfrom pathlib import Path\n"
            "from seca_ros.io.bag.metadata import write_metadata_yaml\n"
            "try:\n    write_metadata_yaml(Path(sys.argv[1]), {'k': 'x' * 10000})\n"
            "except OSError as exc:\n    print(exc)\n    sys.exit(2)\n")
    r = subprocess.run([sys.executable, "-c", code, str(bag)], capture_output=True, text=True,
                       timeout=60, preexec_fn=_full_disk(1000))
    assert r.returncode == 2 and "cannot write" in r.stdout and "File too large" in r.stdout
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml"]
    assert (bag / "metadata.yaml").read_text() == "old: 1\n"


def test_staged_dir_into_a_folder_the_user_kept(tmp_path):
    final = tmp_path / "bags" / "0_a"
    final.mkdir(parents=True)
    (final / "keep.txt").write_text(NOTE)
    with outdir.staged_dir(final) as staged:
        (staged.path / "metrics.json").write_text("{}")
    assert sorted(p.name for p in final.iterdir()) == ["keep.txt", "metrics.json"]
    assert sorted(p.name for p in (tmp_path / "bags").iterdir()) == ["0_a"]
