"""A campaign against hostile surroundings: Dask schedulers that are not (fake servers on
127.0.0.1 that accept and stay silent, or answer garbage), addresses seca does not
support, and Ctrl-C (SIGINT) to a running campaign in a real subprocess."""

from __future__ import annotations

import csv
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from campaign_sigint import interrupt_after_first_bag

BAGS = 12


def seca_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "seca_ros.cli", *args]


class FakeServer:
    """A TCP server on 127.0.0.1 that accepts every connection and then either stays
    silent or sends ``reply`` (bytes that are not Dask's protocol), keeping it open."""

    def __init__(self, reply: bytes | None) -> None:
        self.reply = reply
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.accepted = 0
        self.conns: list[socket.socket] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            self.accepted += 1
            self.conns.append(conn)
            if self.reply is not None:
                conn.sendall(self.reply)

    def __enter__(self) -> FakeServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        for c in self.conns:
            c.close()
        self.sock.close()


def _one_line_exit_2(r: subprocess.CompletedProcess) -> str:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in lines if ln.startswith("seca: error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], r.stderr
    assert len(errors[0].encode()) <= 300
    return errors[0]


@pytest.fixture(scope="module")
def two_bags(tmp_path_factory) -> list[str]:
    from seca_ros.io.session import write_run_bag
    from seca_ros.pipeline.simulate import simulate

    root = tmp_path_factory.mktemp("two")
    _sc, sim, est, _series = simulate("nominal")
    for name in ("a", "b"):
        write_run_bag(root / name, sim.stamps_ns, sim, est)
    return [str(root / "a"), str(root / "b")]


def _start_up_s() -> float:
    """What a `seca analyze --scheduler` process spends before it connects (Python, seca,
    distributed imported), measured now: the machine is shared and its load varies."""
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-c", "import seca_ros.cli, seca_ros.commands.analyze, "
                    "seca_ros.campaign.runner, distributed, distributed.comm"], check=True,
                   timeout=120)
    return time.monotonic() - t0


@pytest.mark.parametrize("reply", [None, b"HTTP/1.1 400 Bad Request\r\n\r\n" * 8,
                                   b"\x00" * 7 + b"\x08" + b"garbage!" * 4],
                         ids=["silent", "http", "short-frame"])
def test_a_server_that_is_not_a_scheduler_is_one_line_in_time(two_bags, tmp_path, reply):
    timeout_s = 4.0
    out = tmp_path / "o"
    start_up = _start_up_s()
    with FakeServer(reply) as server:
        t0 = time.monotonic()
        r = subprocess.run(seca_cmd("analyze", *two_bags, "--out", str(out), "--scheduler",
                                    server.address, "--scheduler-timeout", str(timeout_s)),
                           capture_output=True, text=True, timeout=120)
        elapsed = time.monotonic() - t0
    line = _one_line_exit_2(r)
    assert server.address in line, line
    if reply is None:
        assert "did not answer within 4 s" in line, line
    assert server.accepted >= 1                     # it did reach the server
    # INTERFACES.md: within S + 5 s (beyond the start-up, which the machine's load sets)
    assert elapsed < start_up + timeout_s + 5, (elapsed, start_up)
    if reply is None:
        assert elapsed > timeout_s                   # it did wait for an answer
    assert not out.exists()                          # refused before --out was touched


@pytest.mark.parametrize("address", ["tls://127.0.0.1:8786", "http://127.0.0.1:8786",
                                     "tcp://127.0.0.1", "127.0.0.1:8786", "tcp://:8786",
                                     "inproc://x", "tcp://127.0.0.1:99999",
                                     "tcp://h:1/" + "x" * 400])
def test_unsupported_addresses_are_refused_up_front(two_bags, tmp_path, address):
    out = tmp_path / "o"
    t0 = time.monotonic()
    r = subprocess.run(seca_cmd("analyze", *two_bags, "--out", str(out), "--scheduler",
                                address), capture_output=True, text=True, timeout=60)
    line = _one_line_exit_2(r)
    assert "not tcp://HOST:PORT" in line, line
    assert time.monotonic() - t0 < 5
    assert not out.exists()


@pytest.mark.parametrize("args, fragment", [
    (["--scheduler-timeout", "5"], "needs --scheduler"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--scheduler-timeout", "0"], "positive"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--scheduler-timeout", "nan"], "positive")])
def test_bad_timeout_options(two_bags, tmp_path, args, fragment):
    r = subprocess.run(seca_cmd("analyze", *two_bags, "--out", str(tmp_path / "o"), *args),
                       capture_output=True, text=True, timeout=60)
    assert fragment in _one_line_exit_2(r)


# -- Ctrl-C ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def many_bags(tmp_path_factory) -> Path:
    """BAGS bags for a campaign: one short `seca simulate`, its bag copied."""
    base = tmp_path_factory.mktemp("many")
    r = subprocess.run(seca_cmd("simulate", "--out", str(base / "sim"), "--scenario", "nominal"),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    root = base / "runs"
    for i in range(BAGS):
        shutil.copytree(base / "sim" / "bag", root / f"run{i:02d}")
    return root


def test_sigint_keeps_the_finished_rows(many_bags, tmp_path):
    out = tmp_path / "out"
    res = interrupt_after_first_bag(seca_cmd("analyze", str(many_bags), "--out", str(out),
                                             "--per-bag", "--workers", "2"))
    rest = res.rest
    assert res.returncode is not None, res.seen
    assert res.returncode == 130, res.seen + rest
    assert res.seconds < 4.0, res.seconds          # workers stopped, not waited for
    assert "Traceback" not in rest and "leaked" not in rest, rest
    assert rest.strip().splitlines()[-1].startswith("seca: interrupted:"), rest
    with open(out / "campaign.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == BAGS
    assert sorted(Path(r["bag"]).name for r in rows) == [f"run{i:02d}" for i in range(BAGS)]
    ok = [r for r in rows if r["status"] == "ok"]
    stopped = [r for r in rows if r["status"] == "interrupted"]
    assert len(ok) >= 1 and len(stopped) >= 1 and len(ok) + len(stopped) == BAGS, rows
    assert all(r["samples"] == "2500" for r in ok)
    assert all(r["samples"] == "" and r["start_time_ns"] == "" for r in stopped)
    # the finished bags' folders are whole; nothing else is there, half-written or hidden
    folders = sorted(d.name for d in (out / "bags").iterdir())
    assert len(folders) == len(ok), folders
    for d in (out / "bags").iterdir():
        assert sorted(f.name for f in d.iterdir()) == [
            "estimates.csv", "estimates.png", "metrics.json"]
        assert (d / "estimates.csv").read_text().count("\n") == 2501
    ok_names = {Path(r["bag"]).name for r in ok}
    assert {f.split("_", 1)[1] for f in folders} == ok_names
    assert sorted(f.name for f in out.iterdir()) == ["bags", "campaign.csv", "engagements.csv"]
