"""``seca demo``: the hardware-in-the-loop run as three ROS processes on localhost.

``recorder`` and ``observer`` start first; once the observer's publishers are
matched to the recorder and the recorder holds the latched kiss point (their
``/diagnostics``) and, with ``--live``,
a client watches some topic through the live view (at most :data:`LIVE_WAIT_S`), ``plant_sim``
starts, waits for its own subscribers (observer and recorder on
``motor/state``, recorder on the truth topics), runs the scenario in real time
and exits. When the recorder has every sample of every stream, the observer and
the recorder get SIGINT (then SIGTERM, then SIGKILL, each bounded), and the
report is written from the *live* estimates recorded in the bag, with the
offline re-estimate over the same bag as a check. DDS stays on loopback:
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for the children and this process, and a
ROS_DOMAIN_ID of its own unless the user set one. Node logs go to ``DIR/logs``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rich import progress as rp
from rich.console import Console

from seca_ros import outdir
from seca_ros import topics as T
from seca_ros.errors import SecaError
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.io.session import read_run
from seca_ros.nodes.diagnostics import diagnostic_values, level_of, status_name
from seca_ros.nodes.qos import DIAGNOSTICS_QOS
from seca_ros.params import default_params_file, load_params
from seca_ros.procs import stop_process
from seca_ros.report.fusion_metrics import fused_fields_from_topics
from seca_ros.report.metrics import EstimateSeries, ReportMeta
from seca_ros.report.report import write_report
from seca_ros.report.tables import print_summary
from seca_ros.scenario.scenarios import SCENARIO_NAMES, get_scenario

HELP = "run plant_sim, observer and recorder as ROS processes and report the live estimates"
STREAMS = (T.MOTOR_STATE, *T.TRUTH_TOPICS, *T.ESTIMATE_TOPICS)
DISCOVERY_TIMEOUT_S = 30.0   # process start (imports, numba cache) plus DDS discovery
DRAIN_TIMEOUT_S = 15.0       # plant done -> recorder has every message
STOP_TIMEOUT_S = 10.0        # SIGINT -> exit, before SIGTERM and SIGKILL
LIVE_PORT = 8765             # the live view's default port (INTERFACES.md)
LIVE_WAIT_S = 30.0           # --live: longest wait for a client before the plant starts


class DemoError(SecaError):
    """One-line failure of the demo (a process died, a timeout): ``seca demo`` tells it
    and exits with status 1, as the processes' own failure is not bad input."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/demo", help="report directory (default %(default)s)")
    p.add_argument("--scenario", default="nominal",
                   help=f"scenario name: {', '.join(SCENARIO_NAMES)} (default %(default)s)")
    p.add_argument("--params", action="append", default=None, metavar="FILE",
                   help="parameter file (default: the shipped one); repeatable: later files "
                        "override earlier ones key by key (each node gets them in order)")
    p.add_argument("--live", nargs="?", type=port_number, const=LIVE_PORT, default=None,
                   metavar="PORT",
                   help=f"also run a live_view: watch in Foxglove at ws://localhost:PORT "
                        f"(default {LIVE_PORT}); the run starts when a client subscribes, or "
                        f"after {LIVE_WAIT_S:.0f} s without one")
    outdir.add_overwrite_argument(p)


def port_number(text: str) -> int:
    """``--live PORT``: a TCP port, 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"not a TCP port (0-65535): {text!r}")
    return port


def ros_env() -> dict[str, str]:
    """Environment of the ROS processes: loopback discovery, a domain of our own."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() * 7) % 100))
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Processes:
    """The node processes, each logging to ``logs/<name>.log``; stopped in reverse order."""

    def __init__(self, log_dir: Path, env: dict[str, str]) -> None:
        self.log_dir, self.env = log_dir, env
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: list = []

    def start(self, name: str, module: str, ros_args: list[str]) -> None:
        # created exclusively: never through a link (outdir.prepare removed old logs)
        log = outdir.open_new_file(self.log_dir / f"{name}.log")
        self._logs.append(log)
        cmd = [sys.executable, "-m", module, "--ros-args", *ros_args]
        self.procs[name] = subprocess.Popen(cmd, env=self.env, stdout=log,
                                            stderr=subprocess.STDOUT, start_new_session=True)

    def last_line(self, name: str) -> str:
        try:
            lines = (self.log_dir / f"{name}.log").read_text().strip().splitlines()
        except OSError:
            return ""
        return lines[-1] if lines else ""

    def check(self, allowed_done: tuple[str, ...] = ()) -> None:
        """DemoError if a process ended (with failure, or at all unless allowed)."""
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None and (rc != 0 or name not in allowed_done):
                raise DemoError(f"{name} exited with status {rc}: {self.last_line(name)}")

    def stop(self, name: str) -> int | None:
        """SIGINT, bounded wait, then SIGTERM, then SIGKILL; returns the exit status."""
        return stop_process(self.procs[name], STOP_TIMEOUT_S)

    def stop_all(self) -> dict[str, int | None]:
        codes = {name: self.stop(name) for name in reversed(list(self.procs))}
        for log in self._logs:
            log.close()
        return codes


class DiagnosticsWatch:
    """This process's own rclpy node: the latest ``/diagnostics`` values per status."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("seca_demo", context=self.context)
        self.values: dict[str, dict[str, str]] = {}
        self.levels: dict[str, tuple[int, str]] = {}

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                self.values[st.name] = diagnostic_values(st)
                self.levels[st.name] = (level_of(st), st.message)

        self.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, DIAGNOSTICS_QOS)
        # Diagnostics are 1 Hz: the plain executor is cheap enough here.
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=left)

    def get(self, status: str, key: str, default: int = -1) -> int:
        try:
            return int(self.values[status][key])
        except (KeyError, ValueError):
            return default

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _until(watch: DiagnosticsWatch, procs: Processes, cond, timeout: float,
           allowed_done: tuple[str, ...] = (), tick=None) -> bool:
    """Spin on the diagnostics until ``cond()`` holds (True) or ``timeout`` s pass (False);
    a process that exits meanwhile (but ``allowed_done``) is a DemoError."""
    end = time.monotonic() + timeout
    while not cond():
        procs.check(allowed_done)
        if time.monotonic() > end:
            return False
        watch.spin(0.1)
        if tick is not None:
            tick()
    return True


def _wait(watch: DiagnosticsWatch, procs: Processes, cond, timeout: float, what: str,
          allowed_done: tuple[str, ...] = (), tick=None) -> None:
    if not _until(watch, procs, cond, timeout, allowed_done, tick):
        raise DemoError(f"timed out after {timeout:.0f} s waiting for {what}")


def run_processes(out: Path, scenario_name: str, n_samples: int, params_files: list[Path],
                  ns: str = "/seca", live_port: int | None = None) -> dict[str, int | None]:
    """Start, run and stop the three nodes (and a ``live_view`` on ``live_port``);
    the bag ends up in ``out/bag``."""
    env = ros_env()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"     # run() cleared it (outdir.prepare), or refused
    # 4 Hz diagnostics: the demo waits on them (matching, progress, drained)
    # several --params-file: rcl layers them in order, as load_params does
    common = [*(a for p in params_files for a in ("--params-file", str(p))),
              "-p", "diagnostics_period_s:=0.25"]
    watch = DiagnosticsWatch()
    procs = Processes(log_dir, env)
    plant, observer, recorder = (status_name(n) for n in ("plant_sim", "observer", "recorder"))
    progress = rp.Progress(rp.TextColumn("{task.description}"), rp.BarColumn(),
                           rp.MofNCompleteColumn(), rp.TimeElapsedColumn(),
                           console=Console(stderr=True), transient=True)
    codes: dict[str, int | None] = {}
    try:
        with progress:
            task = progress.add_task("starting recorder and observer", total=n_samples)
            if live_port is not None:
                procs.start("live_view", "seca_ros.nodes.live_view",
                            [*common, "-p", f"port:={live_port}"])
                live_view = status_name("live_view")
                # the port it listens on (--live 0: any free one) from its diagnostics
                _wait(watch, procs, lambda: watch.get(live_view, "port") > 0,
                      DISCOVERY_TIMEOUT_S, "the live view to listen")
                progress.console.print(
                    f"live view: connect Foxglove to ws://localhost:"
                    f"{watch.get(live_view, 'port')} and open config/seca_foxglove_layout.json")
            procs.start("recorder", "seca_ros.nodes.recorder",
                        [*common, "-p", f"output:={bag}"])
            procs.start("observer", "seca_ros.nodes.observer", common)
            _wait(watch, procs, lambda: watch.get(observer, "estimate_subscribers") >= 1,
                  DISCOVERY_TIMEOUT_S, "the recorder to match the observer's estimates")
            # the latched start value of the kiss point in the bag: the observer keeps only
            # the newest (depth 1), so one that reached the recorder only after the learned
            # value was published would be lost (a matched writer is not yet a received
            # sample: the reader may discover the writer later and be repaired later)
            _wait(watch, procs, lambda: watch.get(recorder, f"{T.FUSED_KISS}.messages") >= 1,
                  DISCOVERY_TIMEOUT_S, "the recorder to get the observer's kiss point")
            if live_port is not None:
                # the run starts once a client watches some topic and the relay has matched
                # its publishers (the client sees the run from its first sample), or after
                # LIVE_WAIT_S without one
                progress.update(task, description=f"waiting up to {LIVE_WAIT_S:.0f} s for a "
                                                  "Foxglove client to subscribe")
                if not _until(watch, procs, lambda: watch.get(live_view, "channels_watched") >= 1
                              and watch.get(live_view, "publishers_unmatched") == 0, LIVE_WAIT_S):
                    progress.console.print("live view: no client; running without one")
            progress.update(task, description="starting plant_sim")
            procs.start("plant_sim", "seca_ros.nodes.plant_sim",
                        [*common, "-p", f"scenario:={scenario_name}", "-p", "at_end:=exit",
                         "-p", "min_subscribers:=2", "-p", "min_truth_subscribers:=1",
                         "-p", f"wait_timeout_s:={DISCOVERY_TIMEOUT_S}"])
            progress.update(task, description=f"{scenario_name}: samples published")

            def show() -> None:
                progress.update(task, completed=max(0, watch.get(plant, "samples_published", 0)))

            _wait(watch, procs, lambda: procs.procs["plant_sim"].poll() is not None,
                  DISCOVERY_TIMEOUT_S + n_samples * 1e-3 * 2 + 30.0, "the plant to finish",
                  allowed_done=("plant_sim",), tick=show)
            procs.check(allowed_done=("plant_sim",))
            progress.update(task, completed=n_samples, description="draining to the bag")

            def drained() -> bool:
                return all(watch.get(recorder, f"{t}.messages") >= n_samples for t in STREAMS)

            try:
                _wait(watch, procs, drained, DRAIN_TIMEOUT_S, "the recorder to get every sample",
                      allowed_done=("plant_sim",))
            except DemoError:
                pass  # stop anyway; the counts below and the report show what is missing
    finally:
        codes = procs.stop_all()
        watch.close()
    for name in ("observer", "recorder", "live_view"):
        if codes.get(name) not in (0, None):
            raise DemoError(f"{name} exited with status {codes[name]} on SIGINT: "
                            f"{procs.last_line(name)}")
    return codes


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    params_files = [Path(p) for p in args.params] if args.params else [default_params_file()]
    params = load_params(params_files)                   # ParamError: one line, exit 2
    scenario = get_scenario(args.scenario, params)       # ValueError if unknown
    out = Path(args.out)
    out = outdir.prepare(out, args.overwrite, writes_bag=True)   # links resolved once
    try:
        run_processes(out, scenario.name, scenario.n_samples,
                      [p.resolve() for p in params_files], live_port=args.live)
    except DemoError as exc:
        print(f"seca: error: {exc}", file=sys.stderr)
        return 1
    data = read_run(out / "bag")
    live_keys = ("rise_load", "pi_load", "rise_clutch", "pi_clutch", "fused_load",
                 "fused_clutch", "fused_clutch_sigma")
    missing = [k for k in live_keys if data.get(k) is None]
    if missing:
        print(f"seca: error: the bag has no live estimates ({', '.join(missing)})",
              file=sys.stderr)
        return 1
    # The same bank over the same samples: the live estimates must equal it to the bit,
    # and it gives the contact gate (not a topic) for the report's windows.
    offline = EstimatorBank(params).run_batch(data.stamps_ns, data.theta_m, data.omega_m,
                                              data.u_volts)
    series = EstimateSeries((data.stamps_ns - data.stamps_ns[0]) * 1e-9, data.theta_m,
                            data.omega_m, data.u_volts, data.get("rise_load"),
                            data.get("pi_load"), data.get("rise_clutch"),
                            data.get("pi_clutch"), data.get("truth_load"),
                            data.get("truth_clutch"), data.get("truth_normal_force"),
                            **fused_fields_from_topics(data, params, offline.gate))
    metrics = write_report(out, series, ReportMeta(scenario.name, scenario.t_contact,
                                                   scenario.t_engaged),
                           title=f"seca demo: live estimates ({scenario.name})")
    n = len(data.stamps_ns)
    counts = {k: int(np.count_nonzero(np.isfinite(data.get(k))))
              for k in ("truth_load", "truth_clutch", *live_keys) if data.get(k) is not None}
    diff = max(float(np.nanmax(np.abs(data.get(k) - getattr(offline, k))))
               for k in (*live_keys, "fused_normal_force"))
    complete = n == scenario.n_samples and all(v == n for v in counts.values())
    lines = [
        f"{n}/{scenario.n_samples} motor-state samples in the bag; aligned messages: "
        + ", ".join(f"{k} {v}" for k, v in counts.items()),
        f"live estimates vs the offline EstimatorBank over the same bag: max |diff| {diff:.3g}",
        f"wrote {out}/bag, estimates.csv, estimates.png, metrics.json, logs/ in "
        f"{time.perf_counter() - t_start:.1f} s",
    ]
    print_summary(metrics, lines)
    if not complete:
        print(f"seca: error: incomplete run: {n} samples, estimate/truth counts {counts}",
              file=sys.stderr)
        return 1
    return 0
