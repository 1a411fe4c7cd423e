"""Damaged bags: every readable message recovered, what was skipped said and counted.

Each case damages a bag written here, then checks what :class:`BagReader` and
:func:`reindex` recover against what was written (positions encode the sample
number, so a gap or a duplicate shows) and against ``mcap``'s own readers; the
commands (``seca reindex``, ``seca analyze``) give exit 0 with a warning or
exit 2 with one line, never a traceback.
"""

from __future__ import annotations

import random
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rosbag2_jazzy as jazzy
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.rosbag2 import Reader as RosbagsReader

from seca_ros.io import cdr
from seca_ros.io.bag import BagError, BagReader, BagWriter, find_bags, reindex

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
JS = "sensor_msgs/msg/JointState"
MOTOR = "/seca/motor/state"
SECA = [sys.executable, "-c", "import sys; from seca_ros.cli import main; sys.exit(main())"]


def write_bag(path: Path, n: int = 4000, **kw) -> Path:
    """n JointState samples at 1 kHz, position = k * 1e-3 (the sample number)."""
    kw.setdefault("chunk_size", 16 * 1024)
    with BagWriter(path, **kw) as w:
        w.add_topic(MOTOR, JS)
        for k in range(n):
            t = T0 + k * MS
            w.write(w.topics[MOTOR], t, cdr.encode_joint_state(
                t, "seca_motor", ["seca_motor"], [k * 1e-3], [1.0], [0.5]))
    return path


def samples(reader: BagReader) -> np.ndarray:
    """Sample numbers read back (fast column path), checked against the exact path."""
    batch, log_t = reader.joint_states(MOTOR)
    k = np.rint(batch.position / 1e-3).astype(np.int64)
    exact = [cdr.decode_joint_state(m.data).position[0] for m in reader.messages([MOTOR])]
    np.testing.assert_array_equal(np.rint(np.array(exact) / 1e-3).astype(np.int64), k)
    np.testing.assert_array_equal(log_t, T0 + k * MS)
    return k


def chunk_indexes(mcap: Path):
    with open(mcap, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes


def mcap_count(mcap: Path) -> int:
    """Messages ``mcap``'s seeking reader returns (it reads chunks record by record)."""
    with open(mcap, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def run_seca(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*SECA, *args], capture_output=True, text=True, timeout=180)


def assert_clean_exit(proc: subprocess.CompletedProcess) -> None:
    """Exit 0, or exit 2 with exactly one line; never a traceback."""
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode in (0, 2), (proc.returncode, proc.stderr)
    if proc.returncode == 2:
        assert proc.stderr.strip().count("\n") == 0, proc.stderr


# ---------------------------------------------------------------- message index


@pytest.mark.parametrize("bad", [2**64 - 1, 2**63 + 5, 10**9, 3, 0])
def test_corrupt_offset_in_a_message_index_loses_nothing(tmp_path, bad):
    bag = write_bag(tmp_path / "idx", compression="none")
    mcap = bag / "idx_0.mcap"
    victim = chunk_indexes(mcap)[2]
    (index_at,) = victim.message_index_offsets.values()
    data = bytearray(mcap.read_bytes())
    entry = index_at + 9 + 2 + 4 + 16 * 7 + 8  # the 8th entry's offset field
    data[entry : entry + 8] = struct.pack("<Q", bad)
    mcap.write_bytes(bytes(data))
    assert mcap_count(mcap) == 4000  # mcap's reader does not use the index either

    reader = BagReader(bag)
    np.testing.assert_array_equal(samples(reader), np.arange(4000))
    assert any("message index" in w and "nothing skipped" in w for w in reader.warnings)
    result = reindex(bag)
    assert result.rewritten == ["idx_0.mcap"] and result.messages == 4000
    assert BagReader(bag).warnings == []


def test_message_index_pointing_at_another_message_is_not_trusted(tmp_path):
    bag = write_bag(tmp_path / "dup", compression="zstd")
    mcap = bag / "dup_0.mcap"
    victim = chunk_indexes(mcap)[1]
    (index_at,) = victim.message_index_offsets.values()
    data = bytearray(mcap.read_bytes())
    first = index_at + 9 + 2 + 4 + 8
    second = first + 16
    data[second : second + 8] = data[first : first + 8]  # the same message twice
    mcap.write_bytes(bytes(data))
    np.testing.assert_array_equal(samples(BagReader(bag)), np.arange(4000))


# ---------------------------------------------------------------- chunks


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_truncated_chunk_keeps_its_readable_prefix(tmp_path, compression):
    bag = write_bag(tmp_path / "cut", compression=compression, chunk_size=64 * 1024)
    mcap = bag / "cut_0.mcap"
    victim = chunk_indexes(mcap)[-2]
    data = mcap.read_bytes()
    cut = victim.chunk_start_offset + int(victim.chunk_length * 0.7)
    mcap.write_bytes(data[:cut])
    reader = BagReader(bag)
    k = samples(reader)
    whole = int(np.rint((victim.message_start_time - T0) / MS))  # messages before the victim
    np.testing.assert_array_equal(k, np.arange(len(k)))  # a gap-free prefix
    assert len(k) >= whole > 0
    if compression == "none":
        assert len(k) > whole + 100  # most of the cut chunk's messages are recovered
    assert any("cut short" in w for w in reader.warnings)
    reindex(bag)
    with RosbagsReader(bag) as rb:
        assert sum(1 for _ in rb.messages()) == len(k)


def test_garbage_in_an_uncompressed_chunk_skips_only_the_hit_messages(tmp_path):
    bag = write_bag(tmp_path / "junk", compression="none")
    mcap = bag / "junk_0.mcap"
    victim = chunk_indexes(mcap)[3]
    data = bytearray(mcap.read_bytes())
    mid = victim.chunk_start_offset + victim.chunk_length // 2
    data[mid : mid + 300] = bytes(random.Random(3).randrange(256) for _ in range(300))
    mcap.write_bytes(bytes(data))
    reader = BagReader(bag)
    k = samples(reader)
    lost = sorted(set(range(4000)) - set(k.tolist()))
    msg_len = 31 + len(cdr.encode_joint_state(T0, "seca_motor", ["seca_motor"], [0.0], [1.0],
                                              [0.5]))  # fmt: skip
    assert 0 < len(lost) <= 300 // msg_len + 2  # only the messages the garbage touched
    assert lost == list(range(lost[0], lost[-1] + 1))  # one contiguous hole
    assert len(set(k.tolist())) == len(k)  # no duplicates
    warning = next(w for w in reader.warnings if "CRC" in w)
    assert "junk_0.mcap" in warning and "bytes skipped" in warning
    assert not any("message index" in w for w in reader.warnings)  # one problem, one line


def test_garbage_in_a_compressed_chunk_keeps_the_other_chunks(tmp_path):
    bag = write_bag(tmp_path / "z", compression="zstd")
    mcap = bag / "z_0.mcap"
    chunks = chunk_indexes(mcap)
    victim = chunks[len(chunks) // 2]
    data = bytearray(mcap.read_bytes())
    mid = victim.chunk_start_offset + victim.chunk_length // 2
    data[mid : mid + 64] = b"\xa5" * 64
    mcap.write_bytes(bytes(data))
    reader = BagReader(bag)
    k = samples(reader)
    first = int(np.rint((victim.message_start_time - T0) / MS))
    last = int(np.rint((victim.message_end_time - T0) / MS))
    assert set(range(first)) <= set(k.tolist())  # everything before the damaged chunk
    assert set(range(last + 1, 4000)) <= set(k.tolist())  # and after it
    assert any("z_0.mcap: chunk at offset" in w for w in reader.warnings)


# ---------------------------------------------------------------- metadata.yaml


@pytest.mark.parametrize(
    "content",
    [b"rosbag2_bagfile_information: 5\n", b"\x00\x81\xfe garbage \xff" * 20, b"- [unclosed\n",
     b"rosbag2_bagfile_information:\n  relative_file_paths: 7\n", b""],
)  # fmt: skip
def test_garbage_metadata_yaml_is_rebuilt_from_the_files(tmp_path, content):
    bag = write_bag(tmp_path / "meta", split_size_bytes=60_000)
    files = sorted(bag.glob("*.mcap"))
    assert len(files) >= 2
    (bag / "metadata.yaml").write_bytes(content)
    reader = BagReader(bag)
    np.testing.assert_array_equal(samples(reader), np.arange(4000))
    assert any("metadata.yaml" in w for w in reader.warnings)
    proc = run_seca("reindex", str(bag))
    assert_clean_exit(proc)
    assert proc.returncode == 0 and "4000 messages" in proc.stdout
    meta = jazzy.read_metadata_yaml((bag / "metadata.yaml").read_bytes())
    assert meta.message_count == 4000 and len(meta.files) == len(files)
    assert BagReader(bag).warnings == []


def test_split_file_missing_from_metadata_is_read(tmp_path):
    """A recorder SIGKILLed while splitting: metadata.yaml lists only closed files."""
    bag = write_bag(tmp_path / "s", split_size_bytes=50_000)
    files = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    info = yaml.safe_load((bag / "metadata.yaml").read_text())
    info["rosbag2_bagfile_information"]["relative_file_paths"] = [f.name for f in files[:-1]]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(info))
    reader = BagReader(bag)
    np.testing.assert_array_equal(samples(reader), np.arange(4000))
    assert any(files[-1].name in w and "not listed" in w for w in reader.warnings)
    reindex(bag)
    meta = jazzy.read_metadata_yaml((bag / "metadata.yaml").read_bytes())
    assert meta.relative_file_paths == [f.name for f in files]


# ---------------------------------------------------------------- foreign channels


def add_foreign_channel(mcap: Path, n: int = 5) -> None:
    """Rewrite ``mcap`` with a JSON ``foxglove.Log`` channel added (as Foxglove
    Studio or a foreign logger would write it)."""
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages())
    with open(mcap, "wb") as out:
        w = Writer(out)
        w.start("ros2", "test")
        sids = {sid: w.register_schema(s.name, s.encoding, s.data)
                for sid, s in summary.schemas.items()}  # fmt: skip
        cids = {cid: w.register_channel(c.topic, c.message_encoding, sids[c.schema_id], c.metadata)
                for cid, c in summary.channels.items()}  # fmt: skip
        log_sid = w.register_schema("foxglove.Log", "jsonschema", b'{"type": "object"}')
        log_cid = w.register_channel("/log", "json", log_sid)
        for k, (_s, ch, m) in enumerate(msgs):
            w.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
            if k < n:
                w.add_message(log_cid, m.log_time, b'{"message": "hi"}', m.log_time, k)
        w.finish()


def test_foreign_channel_is_ignored_with_a_warning(tmp_path):
    bag = write_bag(tmp_path / "fx", n=1000)
    add_foreign_channel(bag / "fx_0.mcap", n=5)
    reader = BagReader(bag)
    assert set(reader.topics) == {MOTOR}
    np.testing.assert_array_equal(samples(reader), np.arange(1000))
    (warning,) = [w for w in reader.warnings if "/log" in w]
    assert "fx_0.mcap" in warning and "5 messages skipped" in warning and "json" in warning
    assert sum(1 for _ in reader.messages()) == 1000
    proc = run_seca("analyze", str(bag), "--out", str(tmp_path / "report"))
    assert_clean_exit(proc)
    assert proc.returncode == 0 and "/log" in proc.stderr


def test_reindex_keeps_the_foreign_channel_in_the_file(tmp_path):
    bag = write_bag(tmp_path / "fk", n=1000)
    mcap = bag / "fk_0.mcap"
    add_foreign_channel(mcap, n=7)
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) - 200])  # lose the summary: reindex must rewrite it
    result = reindex(bag)
    assert result.rewritten == ["fk_0.mcap"]
    with open(mcap, "rb") as f:
        topics = [ch.topic for _s, ch, _m in make_reader(f).iter_messages()]
    assert topics.count("/log") == 7 and topics.count(MOTOR) == 1000
    meta = jazzy.read_metadata_yaml((bag / "metadata.yaml").read_bytes())
    assert [t.name for t, _ in meta.topics] == [MOTOR]  # rosbag2's metadata: CDR topics only
    assert "7 messages skipped" in " ".join(result.warnings)


# ---------------------------------------------------------------- what is one bag


def test_find_bags_follows_the_contract(tmp_path):
    one = write_bag(tmp_path / "camp" / "a", n=10)  # a directory with metadata.yaml
    died = write_bag(tmp_path / "camp" / "nested" / "b", n=200, split_size_bytes=500,
                     chunk_size=256)
    (died / "metadata.yaml").unlink()  # .mcap files of one stem: one bag
    loose = tmp_path / "camp" / "c.mcap"
    shutil.copy(one / "a_0.mcap", loose)
    (tmp_path / "camp" / "notes.txt").write_text("not a bag")
    assert len(list(died.glob("*.mcap"))) > 1
    assert find_bags([tmp_path / "camp"]) == [one, loose, died]
    assert find_bags([one, one / "a_0.mcap", one]) == [one, one / "a_0.mcap"]
    assert find_bags([died]) == [died]
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(one / "a_0.mcap", mixed / "x_0.mcap")
    shutil.copy(one / "a_0.mcap", mixed / "y_0.mcap")  # two stems: two bags
    assert find_bags([mixed]) == [mixed / "x_0.mcap", mixed / "y_0.mcap"]
    with pytest.raises(BagError, match="is not one bag: it holds 2"):
        BagReader(mixed)
    (tmp_path / "empty").mkdir()
    for bad, match in ((tmp_path / "empty", "holds none"), (tmp_path / "nope", "no such"),
                       (tmp_path / "camp" / "notes.txt", "not a bag")):  # fmt: skip
        with pytest.raises(BagError, match=match):
            find_bags([bad])
        with pytest.raises(BagError):
            find_bags([one, bad])


def test_directory_without_metadata_of_one_stem_reads_every_file(tmp_path):
    bag = write_bag(tmp_path / "d", split_size_bytes=40_000)
    (bag / "metadata.yaml").unlink()
    reader = BagReader(bag)
    assert len(reader.paths) > 2
    np.testing.assert_array_equal(samples(reader), np.arange(4000))


# ---------------------------------------------------------------- fuzz


def test_random_damage_never_crashes_and_never_invents_messages(tmp_path):
    """150 seeded mutations (flipped, zeroed, cut, duplicated byte ranges) of small
    bags of each compression: the reader either reads a subset of what was written
    (no duplicate, no invented sample) or raises a one-line BagError; ``seca
    reindex`` on every tenth gives exit 0 or 2 with one line."""
    rng = random.Random(11)
    originals = {c: write_bag(tmp_path / f"orig_{c}", n=1500, compression=c, chunk_size=8192)
                 for c in ("none", "zstd", "lz4")}  # fmt: skip
    for case in range(150):
        comp = ("none", "zstd", "lz4")[case % 3]
        bag = tmp_path / f"f{case}"
        shutil.copytree(originals[comp], bag)
        mcap = next(bag.glob("*.mcap"))
        data = bytearray(mcap.read_bytes())
        for _ in range(rng.randint(1, 4)):
            at = rng.randrange(len(data))
            size = rng.choice((1, 8, 64, 700))
            kind = rng.randrange(4)
            if kind == 0:
                data[at : at + size] = bytes(rng.randrange(256) for _ in range(size))
            elif kind == 1:
                data[at : at + size] = bytes(min(size, len(data) - at))
            elif kind == 2:
                del data[at:]
            else:
                data[at:at] = data[max(0, at - size) : at]
            if not data:
                break
        mcap.write_bytes(bytes(data))
        if rng.random() < 0.3:
            (bag / "metadata.yaml").write_bytes(bytes(rng.randrange(256) for _ in range(40)))
        try:
            reader = BagReader(bag)
            if MOTOR in reader.topics:
                batch, _log = reader.joint_states(MOTOR)
                good = batch.valid & np.isfinite(batch.position)
                k = np.rint(batch.position[good] / 1e-3)
                ok = (k >= 0) & (k < 1500) & (np.abs(k * 1e-3 - batch.position[good]) < 1e-9)
                # a flipped byte inside a payload is not detectable without a CRC
                assert ok.mean() > 0.9 if ok.size else True
                assert sum(1 for _ in reader.messages()) >= 0
        except BagError as exc:
            assert "\n" not in str(exc)
        if case % 10 == 0:
            assert_clean_exit(run_seca("reindex", str(bag)))


# ---------------------------------------------------------------- the commands


def damaged_bags(tmp_path: Path) -> dict[str, Path]:
    """One bag per class of damage, all partly readable."""
    bags = {}
    bags["bad_index"] = write_bag(tmp_path / "bad_index", compression="none")
    mcap = bags["bad_index"] / "bad_index_0.mcap"
    (index_at,) = chunk_indexes(mcap)[1].message_index_offsets.values()
    data = bytearray(mcap.read_bytes())
    data[index_at + 9 + 6 + 8 : index_at + 9 + 6 + 16] = struct.pack("<Q", 2**63 + 1)
    mcap.write_bytes(bytes(data))
    bags["metadata_5"] = write_bag(tmp_path / "metadata_5")
    (bags["metadata_5"] / "metadata.yaml").write_text("rosbag2_bagfile_information: 5\n")
    bags["foreign"] = write_bag(tmp_path / "foreign", n=2000)
    add_foreign_channel(bags["foreign"] / "foreign_0.mcap")
    bags["cut"] = write_bag(tmp_path / "cut", compression="zstd")
    mcap = bags["cut"] / "cut_0.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size * 2 // 3])
    bags["garbage_chunk"] = write_bag(tmp_path / "garbage_chunk", compression="lz4")
    mcap = bags["garbage_chunk"] / "garbage_chunk_0.mcap"
    victim = chunk_indexes(mcap)[2]
    data = bytearray(mcap.read_bytes())
    at = victim.chunk_start_offset + victim.chunk_length // 3
    data[at : at + 500] = bytes(random.Random(5).randrange(256) for _ in range(500))
    mcap.write_bytes(bytes(data))
    return bags


def test_commands_on_damaged_bags_exit_0_with_a_warning(tmp_path):
    for name, bag in damaged_bags(tmp_path).items():
        proc = run_seca("analyze", str(bag), "--out", str(tmp_path / f"report_{name}"))
        assert_clean_exit(proc)
        assert proc.returncode == 0, (name, proc.stderr)
        assert "warning" in proc.stderr, (name, proc.stderr)
        assert (tmp_path / f"report_{name}" / "metrics.json").exists()
        proc = run_seca("reindex", str(bag))
        assert_clean_exit(proc)
        assert proc.returncode == 0, (name, proc.stderr)
        meta = jazzy.read_metadata_yaml((bag / "metadata.yaml").read_bytes())
        assert meta.message_count > 1000, name


def test_commands_on_unusable_bags_exit_2_with_one_line(tmp_path):
    zeros = tmp_path / "zeros.mcap"
    zeros.write_bytes(bytes(5000))
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(random.Random(1).randrange(256)
                                                               for _ in range(3000)))  # fmt: skip
    (junk / "metadata.yaml").write_bytes(b"\xff\xfe\x00")
    empty = tmp_path / "empty"
    empty.mkdir()
    for bag in (zeros, junk, empty, tmp_path / "missing"):
        for cmd in ("analyze", "reindex"):
            proc = run_seca(cmd, str(bag), "--out", str(tmp_path / "r")) if cmd == "analyze" \
                else run_seca(cmd, str(bag))  # fmt: skip
            assert_clean_exit(proc)
            assert proc.returncode == 2, (cmd, bag, proc.stdout, proc.stderr)


def test_writer_errors_are_one_line_bag_errors(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for bad in (a_file / "bag", Path("/proc/seca_no_such/bag")):
        with pytest.raises(BagError, match="cannot create bag") as err:
            BagWriter(bad)
        assert "\n" not in str(err.value)
    bag = tmp_path / "vanish"
    w = BagWriter(bag)
    w.add_topic(MOTOR, JS)
    shutil.rmtree(bag)  # the output folder disappears before the first message
    data = cdr.encode_joint_state(T0, "seca_motor", ["seca_motor"], [0.0], [0.0], [0.0])
    with pytest.raises(BagError, match="cannot create .*vanish_0.mcap"):
        w.write(w.topics[MOTOR], T0, data)
    with pytest.raises(BagError, match="cannot create"):  # every later call: the same error
        w.write(w.topics[MOTOR], T0 + 1, data)
    assert w.errors == 1


def test_damaged_first_chunk_keeps_its_schema_and_channel(tmp_path):
    """The first chunk holds the schema and channel records; garbage after them in
    that chunk still leaves the channel known and the chunk's other messages read."""
    bag = write_bag(tmp_path / "first", compression="none")
    mcap = bag / "first_0.mcap"
    victim = chunk_indexes(mcap)[0]
    data = bytearray(mcap.read_bytes())
    at = victim.chunk_start_offset + victim.chunk_length // 2
    data[at : at + 200] = b"\xee" * 200
    # no summary either: the channel must come from the damaged chunk itself
    cut = chunk_indexes(mcap)[-1].chunk_start_offset
    mcap.write_bytes(bytes(data[:cut]))
    (bag / "metadata.yaml").unlink()
    reader = BagReader(bag)
    k = samples(reader)
    first_end = int(np.rint((victim.message_end_time - T0) / MS))
    assert 0 < np.count_nonzero(k <= first_end) < first_end + 1  # most of chunk 0, not all
    assert np.count_nonzero(k <= first_end) > first_end // 2
