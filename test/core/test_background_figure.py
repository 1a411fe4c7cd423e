"""estimates.png from the forked child equals the one rendered in-process, the lines are
decimated before they are sent, and a child that fails leaves the figure to the parent."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from seca_ros.report.background import BackgroundFigure
from seca_ros.report.metrics import EstimateSeries, ReportMeta
from seca_ros.report.report import PLOT_POINTS, plot_data, render_plot


def _series(n: int) -> EstimateSeries:
    t = np.arange(n) * 1e-3
    s = np.sin(t)
    fn = np.where(t > 0.3 * t[-1], 100.0, 0.0)
    return EstimateSeries(t, s, s, s, s + 0.01, s - 0.01, 2 * s, 2 * s + 0.1, s, 2 * s, fn)


def test_plot_data_is_decimated_whatever_the_length():
    data = plot_data(_series(600_000), ReportMeta("x", 0.2, 0.4), "long")
    lines = [ln for panel in data["lines"].values() for ln in panel]
    assert len(lines) == 8                                   # 3 + 3 + 2 error lines
    for _who, _name, x, y in lines:
        assert len(x) == len(y) <= PLOT_POINTS
    # min/max per bucket: the extremes survive decimation
    assert max(float(np.max(y)) for w, _n, _x, y in data["lines"]["load"] if w == "rise") == \
        pytest.approx(1.01, abs=1e-6)


def test_child_renders_the_same_png_as_this_process(tmp_path):
    assert threading.active_count() == 1, "the child is only forked from one thread"
    data = plot_data(_series(5000), ReportMeta("x", 1.0, 2.0), "same bytes")
    fig = BackgroundFigure().start()
    assert fig.pid is not None
    assert fig.render(tmp_path / "child.png", data)
    fig.wait()
    render_plot(tmp_path / "here.png", data)
    child = (tmp_path / "child.png").read_bytes()
    assert child[:8] == b"\x89PNG\r\n\x1a\n" and len(child) > 20_000
    assert child == (tmp_path / "here.png").read_bytes()


def test_the_lines_are_handed_over_while_the_child_is_still_busy(tmp_path):
    """The figure's lines go down the pipe at once, without the child reading them: the
    sender thread is done long before the child (here still in its prefetch) reads, so
    it never waits for the GIL again and again while the command writes the CSV."""
    import pickle
    import time

    assert threading.active_count() == 1, "the child is only forked from one thread"
    data = plot_data(_series(600_000), ReportMeta("x", 1.0, 2.0), "handed over")
    size = len(pickle.dumps((str(tmp_path / "e.png"), data), protocol=pickle.HIGHEST_PROTOCOL))
    assert 65_536 < size < 1 << 20                        # more than a default pipe holds
    fig = BackgroundFigure().start(prefetch=lambda: time.sleep(3.0) or "read")
    t0 = time.perf_counter()
    assert fig.render(tmp_path / "e.png", data)
    fig._sender.join(timeout=10.0)
    handed = time.perf_counter() - t0
    assert fig.prefetched() == (True, "read")             # the child's prefetch ends later
    waited = time.perf_counter() - t0
    fig.wait()
    assert (tmp_path / "e.png").stat().st_size > 20_000
    assert handed < 0.25 * waited, (handed, waited)


def test_failed_child_leaves_the_figure_to_the_parent(tmp_path):
    data = plot_data(_series(500), ReportMeta("x", 0.1, 0.2), "fallback")
    missing = tmp_path / "no_such_dir" / "e.png"
    fig = BackgroundFigure().start()
    assert fig.render(missing, data)
    # the child cannot write there either; the parent's own render raises the real error
    # (one line naming the file: an OSError and a SecaError, outdir.OutputWriteError)
    with pytest.raises(OSError, match="e.png: No such file or directory"):
        fig.wait()
    assert fig.pid is None


def test_unused_child_exits_when_let_go():
    fig = BackgroundFigure().start()
    pid = fig.pid
    fig.wait()                              # never given a figure: it just ends
    assert pid is not None and fig.pid is None


def test_prefetch_comes_back_from_the_child_and_a_failure_is_left_to_the_parent():
    import os

    fig = BackgroundFigure().start(prefetch=lambda: {"pid": os.getpid(),
                                                     "x": np.arange(100_000)})
    ok, value = fig.prefetched()
    fig.wait()
    assert ok and value["pid"] != os.getpid() and np.array_equal(value["x"], np.arange(100_000))
    assert value["x"].flags.writeable          # the estimators take it without a copy
    assert value["x"].flags.aligned and value["x"].ctypes.data % 8 == 0

    def broken():
        raise ValueError("not a bag")

    fig = BackgroundFigure().start(prefetch=broken)
    assert fig.prefetched() == (False, None)      # the parent reads, and meets the error
    fig.wait()


def _fused_series(n: int) -> EstimateSeries:
    t = np.arange(n) * 1e-3
    s = np.sin(t)
    on = t > 0.3 * t[-1]
    fn = np.where(on, 100.0, 0.0)
    mu = np.where(on, 0.3 + 0.01 * s, np.nan)
    kiss = np.where(on, 1e-4, np.nan)
    return EstimateSeries(t, s, s, s, s + 0.01, s - 0.01, 2 * s, 2 * s + 0.1, s, 2 * s, fn,
                          fused_load=s + 0.005, fused_clutch=2 * s + 0.05, fused_normal_force=fn,
                          mu_hat=mu, kiss_hat=kiss, fused_gate=on.astype(float),
                          truth_mu=np.where(on, 0.3, np.nan), truth_kiss=np.full(n, 1.1e-4))


def test_figure_drawn_empty_first_gives_the_same_png(tmp_path):
    """The child's head start (the empty figure drawn before the data) changes no byte."""
    from seca_ros.report.report import empty_figure, warm_up

    data = plot_data(_fused_series(20_000), ReportMeta("x", 5.0, 8.0), "warm")
    assert data["fused"] and data["lines"]["mu"] and data["lines"]["kiss"]
    render_plot(tmp_path / "cold.png", data)
    cold = (tmp_path / "cold.png").read_bytes()
    assert len(cold) > 20_000
    for stop_after in (0, 2, 99):           # no head start, an interrupted one, all axes
        empty = empty_figure(fused=True)
        calls: list[int] = []

        def stop(calls=calls, stop_after=stop_after) -> bool:
            calls.append(1)
            return len(calls) > stop_after

        warm_up(empty, stop=stop)
        assert len(calls) == min(stop_after + 1, len(empty[1].axes))
        render_plot(tmp_path / "warm.png", data, empty)
        assert cold == (tmp_path / "warm.png").read_bytes(), stop_after
    # a head start of the wrong shape is not used: a fresh figure is drawn
    wrong = empty_figure(fused=False)
    render_plot(tmp_path / "fresh.png", data, wrong)
    assert (tmp_path / "fresh.png").read_bytes() == cold


def test_child_renders_the_fused_figure_as_this_process(tmp_path):
    import time

    data = plot_data(_fused_series(20_000), ReportMeta("x", 5.0, 8.0), "child, fused")
    fig = BackgroundFigure().start()
    time.sleep(3.0)           # the child has imported matplotlib and drawn its empty figure
    assert fig.render(tmp_path / "child.png", data)
    fig.wait()
    render_plot(tmp_path / "here.png", data)
    assert (tmp_path / "child.png").read_bytes() == (tmp_path / "here.png").read_bytes()


def test_abandoned_child_is_stopped_at_once():
    """A command that fails on bad input after the fork does not wait for matplotlib."""
    import os
    import time

    fig = BackgroundFigure().start(prefetch=lambda: time.sleep(30))
    pid = fig.pid
    t0 = time.perf_counter()
    fig.abandon()
    assert time.perf_counter() - t0 < 5.0 and fig.pid is None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)                     # reaped, not a zombie
    assert fig.prefetched() == (False, None)


def test_decimation_keeps_the_end_of_the_run():
    """A run whose length is no multiple of the bucket: the last samples are drawn too."""
    from seca_ros.report.report import _decimate

    for n in (2001, 600_599, 1_000_001):
        t = np.arange(n) * 1e-3
        y = np.zeros(n)
        y[-3], y[n // 3] = 5.0, -3.0           # a spike in the run's last bucket, one inside
        ti, yi = _decimate(t, y)
        assert len(ti) <= PLOT_POINTS and np.all(np.diff(ti) >= 0)
        assert yi.max() == 5.0 and yi.min() == -3.0 and ti[-1] >= t[-3]


def test_decimation_ignores_nan_and_keeps_a_gap():
    """NaN (no estimate yet, no truth) never hides a bucket's extremes; a bucket that is
    all NaN stays NaN, so the line shows a gap there."""
    from seca_ros.report.report import _decimate

    n = 600_000
    t = np.arange(n) * 1e-3
    y = np.sin(t)
    y[::7] = np.nan                                 # NaN inside every bucket
    y[:1000] = np.nan                               # whole buckets of NaN at the start
    y[n // 2] = 9.0
    ti, yi = _decimate(t, y)
    assert np.nanmax(yi) == 9.0 and np.nanmin(yi) == np.nanmin(y)
    assert np.isnan(yi[0]) and np.isfinite(yi[len(yi) // 4:]).all()


def test_no_child_when_sigchld_is_ignored():
    """Inherited SIG_IGN for SIGCHLD loses the child's exit status: everything is done here."""
    import signal

    old = signal.signal(signal.SIGCHLD, signal.SIG_IGN)
    try:
        fig = BackgroundFigure().start(prefetch=lambda: 1)
        assert fig.pid is None
        assert fig.prefetched() == (False, None)
        assert not fig.render("unused.png", {})
        fig.wait()
    finally:
        signal.signal(signal.SIGCHLD, old)
