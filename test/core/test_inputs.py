"""Opening user input (INTERFACES.md "Inputs", seca_ros/inputs.py): regular files only,
checked without opening (a FIFO never blocks), size caps, YAML limits; every refusal one
line naming the file, at most 300 bytes, in bounded time and memory, no traceback.

The limits are pinned at their boundaries (64 levels pass, 65 do not; 1,000 alias
expansions pass, 1,001 do not; 100-character numbers pass, 101 do not), and the hostile
files of the issue (a billion-laughs file of a few hundred bytes, /dev/zero, a FIFO,
5,000 digits, 50,000 brackets) go through the real ``seca`` command."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from seca_ros import inputs
from seca_ros.errors import CanConfigError, CanLogError, ParamError, SecaError
from seca_ros.estimation.kiss_state import KissStateError, load_kiss_state
from seca_ros.params import load_params, read_yaml_file

SECA = str(Path(sys.executable).with_name("seca"))


def laughs(levels: int, fan: int = 9) -> str:
    """The billion-laughs document: ``levels`` anchors of ``fan`` aliases each, so the
    last one unfolds fan**levels strings (10 levels of 9: 3.5e9, 480 bytes)."""
    lines = [f"a0: &a0 [{', '.join(['lol'] * fan)}]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * fan)}]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


def nested(depth: int) -> str:
    return "x: " + "[" * depth + "1" + "]" * depth + "\n"


# --- the limits, at their boundaries ---------------------------------------------------

def test_depth_limit_is_64_levels():
    # "x: [[...]]": the top mapping is one level, the brackets the rest
    assert inputs.load_yaml(nested(63), "f")["x"] is not None
    with pytest.raises(inputs.InputError, match="nested deeper than 64"):
        inputs.load_yaml(nested(64), "f")


def test_alias_limit_counts_the_unfolded_document():
    # 1,000 aliases of a scalar anchor: exactly at the limit
    ok = "a: &x 1\nb: [" + ", ".join(["*x"] * 1000) + "]\n"
    assert len(inputs.load_yaml(ok, "f")["b"]) == 1000
    with pytest.raises(inputs.InputError, match="more than 1000 alias"):
        inputs.load_yaml(ok.replace("[*x", "[*x, *x"), "f")
    # anchors of 10 aliases each: a1 unfolds 10, a2 10 x (1 + 10) = 110, a3 1,110 (too
    # many, though the file has only 30 alias events)
    with pytest.raises(inputs.InputError, match="alias"):
        inputs.load_yaml(laughs(4, fan=10), "f")
    assert inputs.load_yaml(laughs(3, fan=10), "f")["a2"][0][0][0] == "lol"   # 120: fine


def test_an_alias_cannot_nest_past_the_depth_limit():
    deep = "a: &d " + "[" * 40 + "1" + "]" * 40 + "\nb: " + "[" * 30 + "*d" + "]" * 30 + "\n"
    with pytest.raises(inputs.InputError, match="through alias"):
        inputs.load_yaml(deep, "f")


def test_number_length_limit_is_100_characters():
    assert inputs.load_yaml("x: " + "7" * 100 + "\n", "f")["x"] == int("7" * 100)
    for number in ("7" * 101, "1." + "5" * 99, "-" + "9" * 100, "0x" + "f" * 99):
        with pytest.raises(inputs.InputError, match="a number of"):
            inputs.load_yaml(f"x: {number}\n", "f")
    text = "a long text " + "x" * 500
    assert inputs.load_yaml(f"x: {text}\n", "f")["x"] == text   # not a number: kept
    assert inputs.load_yaml(f"x: '{'7' * 300}'\n", "f")["x"] == "7" * 300   # quoted: text


def test_the_billion_laughs_is_refused_at_once_in_little_memory():
    text = laughs(10)
    assert len(text.encode()) < 600
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with pytest.raises(inputs.InputError) as exc:
        inputs.load_yaml(text, "bomb.yaml")
    took = time.perf_counter() - t0
    assert took < 0.5, took
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 50_000   # kB
    assert str(exc.value).startswith("bomb.yaml: YAML unfolds more than 1000")


def test_50000_brackets_and_5000_digits_are_refused_fast():
    for text, fragment in ((nested(50_000), "nested"), ("x: " + "1" * 5000 + "\n", "number")):
        t0 = time.perf_counter()
        with pytest.raises(inputs.InputError, match=fragment):
            inputs.load_yaml(text, "f")
        assert time.perf_counter() - t0 < 0.5


# --- files -----------------------------------------------------------------------------

def test_not_a_regular_file_is_refused_without_opening(tmp_path):
    fifo = tmp_path / "params.yaml"
    os.mkfifo(fifo)
    for path, kind in ((fifo, "a FIFO"), (Path("/dev/zero"), "a character device"),
                       (tmp_path, "a directory")):
        t0 = time.perf_counter()
        with pytest.raises(ParamError) as exc:
            read_yaml_file(path)                     # blocks for ever if it opened the FIFO
        assert time.perf_counter() - t0 < 0.5
        assert str(exc.value) == f"{path}: {kind}, not a regular file"
    with pytest.raises(KissStateError, match="a FIFO"):
        load_kiss_state(fifo)


def test_size_caps(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"# " + b"x" * (inputs.PARAM_FILE_MAX - 3) + b"\n")   # exactly 1 MiB
    assert read_yaml_file(big) is None                     # a comment: allowed, empty
    big.write_bytes(b"# " + b"x" * (inputs.PARAM_FILE_MAX - 2) + b"\n")   # one byte more
    with pytest.raises(ParamError, match="more than the 1 MiB allowed"):
        load_params(big)
    with pytest.raises(KissStateError, match="more than the 1 MiB"):
        load_kiss_state(big)
    from seca_ros.io.can_codec import MotorCodec, default_dbc_path

    dbc = tmp_path / "big.dbc"
    dbc.write_bytes(default_dbc_path().read_bytes() + b"\n" * (inputs.DBC_FILE_MAX + 1))
    with pytest.raises(CanConfigError, match="more than the 10 MiB"):
        MotorCodec(dbc)
    dbc.write_bytes(default_dbc_path().read_bytes())
    assert MotorCodec(dbc).encoder_id == 0x181              # the same file, small: loads


def test_error_lines_name_the_file_within_300_bytes(tmp_path):
    deep = tmp_path
    for i in range(12):                                   # a path of about 1,000 characters
        deep = deep / ("folder_with_a_long_name_" + "x" * 50 + str(i))
    deep.mkdir(parents=True)
    bomb = deep / "bomb.yaml"
    bomb.write_text(laughs(10))
    with pytest.raises(ParamError) as exc:
        load_params(bomb)
    msg = str(exc.value)
    assert len(f"seca: error: {msg}".encode()) <= 300 and "\n" not in msg
    assert msg.startswith(str(tmp_path)[:30]) and "bomb.yaml: YAML unfolds" in msg
    assert len(str(bomb)) > 900


def test_bag_can_log_and_metadata_inputs(tmp_path):
    from seca_ros.io.bag import BagError, BagReader
    from seca_ros.io.can_codec import MotorCodec
    from seca_ros.io.can_decoder import MotorFrameDecoder
    from seca_ros.io.can_log import read_log

    fifo = tmp_path / "rec.mcap"
    os.mkfifo(fifo)
    with pytest.raises(BagError, match="rec.mcap: a FIFO"):
        BagReader(fifo)
    log = tmp_path / "drive.log"
    os.mkfifo(log)
    with pytest.raises(CanLogError, match="CAN log .*drive.log: a FIFO"):
        list(read_log(log, MotorFrameDecoder(MotorCodec())))
    assert issubclass(inputs.InputError, SecaError)


def test_a_bag_whose_metadata_is_a_bomb_is_read_from_its_mcap(tmp_path):
    from seca_ros.io.bag import BagReader, BagWriter

    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        w.add_topic("/t", "std_msgs/msg/Float64")
        for k in range(5):
            w.write(w.topics["/t"], 1_000 + k, b"\x00\x01\x00\x00" + bytes(8))
    (bag / "metadata.yaml").write_text(laughs(10))
    t0 = time.perf_counter()
    reader = BagReader(bag)
    assert time.perf_counter() - t0 < 2.0
    assert reader.topics["/t"].count == 5
    assert any("alias" in w and "using the .mcap files" in w for w in reader.warnings)


def test_qos_text_in_a_bag_is_held_to_the_limits():
    from seca_ros.io.bag.metadata import parse_qos

    assert parse_qos(laughs(10)) == []                 # refused: no profiles, no hang
    assert parse_qos(yaml.safe_dump([{"depth": 7}]))[0]["depth"] == 7


# --- through the real command ------------------------------------------------------------

def _hostile(tmp_path: Path) -> dict[str, Path]:
    files = {"bomb": tmp_path / "bomb.yaml", "digits": tmp_path / "digits.yaml",
             "brackets": tmp_path / "brackets.yaml", "fifo": tmp_path / "fifo.yaml",
             "zero": Path("/dev/zero")}
    files["bomb"].write_text(laughs(10))
    files["digits"].write_text("x: " + "1" * 5000 + "\n")
    files["brackets"].write_text(nested(50_000))
    os.mkfifo(files["fifo"])
    return files


def _one_line(r: subprocess.CompletedProcess, took: float, bound: float) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("seca: error: "), r.stderr[-2000:]
    assert len(lines[0].encode()) <= 300 and "Traceback" not in r.stderr
    assert took < bound, (took, bound)
    return lines[0]


def _run(*args: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    r = subprocess.run([SECA, *args], capture_output=True, text=True, timeout=60)
    return r, time.perf_counter() - t0


def test_hostile_files_through_seca(tmp_path):
    files = _hostile(tmp_path)
    # what the command costs to refuse a missing file: the bound is the contract's 5 s,
    # or three times that on a loaded machine
    r, base = _run("simulate", "--params", str(tmp_path / "missing.yaml"), "--no-bag",
                   "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    bound = max(5.0, 3.0 * base)
    expect = {"bomb": "alias expansions", "digits": "a number of 5,000 characters",
              "brackets": "nested deeper than 64", "fifo": "a FIFO, not a regular file",
              "zero": "a character device"}
    for name, path in files.items():
        r, took = _run("simulate", "--params", str(path), "--no-bag", "--out",
                       str(tmp_path / "o"))
        assert expect[name] in _one_line(r, took, bound), name
    bag = tmp_path / "x.mcap"
    bag.write_bytes(b"")
    for name in ("bomb", "fifo", "zero"):
        r, took = _run("analyze", str(bag), "--kiss-state", str(files[name]), "--out",
                       str(tmp_path / "a"))
        assert _one_line(r, took, bound).startswith("seca: error: --kiss-state"), name
    fifo_log = tmp_path / "drive.log"
    os.mkfifo(fifo_log)
    r, took = _run("can-decode", str(fifo_log), "--out", str(tmp_path / "b"))
    assert "a FIFO" in _one_line(r, took, bound)
    fifo_mcap = tmp_path / "rec.mcap"
    os.mkfifo(fifo_mcap)
    r, took = _run("analyze", str(fifo_mcap), "--out", str(tmp_path / "c"))
    assert "a FIFO" in _one_line(r, took, bound)
    assert not (tmp_path / "o").exists() and not (tmp_path / "b").exists()


# --- the state file (fusion.state_file, --kiss-state) ------------------------------------

def test_state_file_write_ignores_planted_links_and_is_locked(tmp_path):
    from seca_ros.estimation.kiss_state import KissStateFile, save_kiss_state

    state = tmp_path / "kiss.yaml"
    victim = tmp_path / "victim.txt"
    victim.write_text("the user's file\n")
    # the fixed temporary names of before, and a folder's worth of guesses
    for name in (".kiss.yaml.tmp", "kiss.yaml.tmp", *(f".kiss.yaml.{i}.tmp" for i in range(50))):
        os.symlink(victim, tmp_path / name)
    save_kiss_state(state, 1.5e-3, 2, 123)
    assert victim.read_text() == "the user's file\n"
    assert load_kiss_state(state) == 1.5e-3
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".seca-tmp")]

    first = KissStateFile(state)
    second = KissStateFile(state)                # another observer on the same file
    assert first.persistent and not second.persistent
    assert "holds its lock" in second.reason
    assert second.save(1.9e-3, 3, 456) is False and load_kiss_state(state) == 1.5e-3
    assert first.save(1.7e-3, 3, 456) is True and load_kiss_state(state) == 1.7e-3
    assert second.load() == 1.7e-3               # the second still starts from it
    first.close()
    third = KissStateFile(state)                 # the lock is free again
    assert third.persistent
    third.close()
    second.close()


def test_a_non_regular_state_path_is_refused(tmp_path):
    from seca_ros.estimation.kiss_state import KissStateFile

    fifo = tmp_path / "kiss.yaml"
    os.mkfifo(fifo)
    for path, kind in ((fifo, "a FIFO"), (tmp_path, "a directory")):
        with pytest.raises(KissStateError) as exc:
            KissStateFile(path)
        assert str(exc.value) == f"fusion.state_file {path}: {kind}, not a regular file"
    assert KissStateFile(tmp_path / "new.yaml").load() is None    # not there yet: fine
    os.symlink(tmp_path / "elsewhere.yaml", tmp_path / "link.yaml")
    with pytest.raises(KissStateError, match="a symbolic link"):
        KissStateFile(tmp_path / "link.yaml")
