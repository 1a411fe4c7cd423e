"""A live python-can bus as a source of motor samples: :func:`open_bus` (listen-only)
and :class:`BusReader` (a receive thread with reconnection) through the one
:class:`~seca_ros.io.can_decoder.MotorFrameDecoder`. No rclpy: the ``can_bridge`` node
only wires a :class:`BusReader` to its publishers. CAN log files are
:mod:`seca_ros.io.can_log`'s.

Listen-only. The bridge never calls ``send``. With ``listen_only=True``
:func:`open_bus` also asks the interface not to take part in the bus at all (no
ACK bits, no error frames), where python-can exposes that:

- ``socketcan``: listen-only is a property of the kernel link, not of a socket;
  an administrator sets it with ``ip link set can0 type can bitrate 1000000
  listen-only on`` (bitrate too is the link's, python-can ignores it here). The
  socket is opened with ``receive_own_messages=False``.
- ``pcan``: ``state=BusState.PASSIVE`` (PCAN_LISTEN_ONLY).
- ``kvaser``: ``driver_mode=False`` (canDRIVER_SILENT).
- ``vector``, ``slcan``: ``listen_only=True``.
- ``virtual`` (tests): no physical bus, nothing to do.
- any other interface: opened normally; listen-only then depends on its
  configuration outside python-can (the bridge still never transmits).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can

from seca_ros.io.can_decoder import CanSample, MotorFrameDecoder

LISTEN_ONLY_KWARGS: dict[str, dict[str, Any]] = {
    "socketcan": {},
    "pcan": {"state": can.BusState.PASSIVE},
    "kvaser": {"driver_mode": False},
    "vector": {"listen_only": True},
    "slcan": {"listen_only": True},
    "virtual": {},
}

def open_bus(interface: str, channel: str, bitrate: int = 1_000_000,
             listen_only: bool = True) -> can.BusABC:
    """Open a python-can bus for receiving only (see the module docstring).

    ``bitrate`` [bit/s] is passed to the interfaces that configure it themselves.
    Raises whatever the interface raises when the device is absent.
    """
    kwargs: dict[str, Any] = {"receive_own_messages": False}
    if interface != "socketcan":
        kwargs["bitrate"] = int(bitrate)
    if listen_only:
        kwargs.update(LISTEN_ONLY_KWARGS.get(interface, {}))
    return can.Bus(interface=interface, channel=channel, **kwargs)


def listen_only_supported(interface: str) -> bool:
    """Whether :func:`open_bus` can make ``interface`` listen-only by itself."""
    return interface in LISTEN_ONLY_KWARGS and interface != "socketcan"


@dataclass(frozen=True)
class BusStatus:
    """Snapshot of a :class:`BusReader`'s connection, for diagnostics."""

    connected: bool
    state: str            # ACTIVE / PASSIVE / ERROR (python-can BusState) or DISCONNECTED
    bus_errors: int       # receive failures, failed opens and error frames
    error_frames: int
    reconnects: int       # successful opens after the first
    last_error: str
    down_since_s: float | None  # time.monotonic() when the bus went away, else None


class BusReader:
    """Receives from a bus in a thread and hands decoded samples to ``on_samples``.

    ``open_bus`` is called (again) whenever there is no bus: at start and after a
    receive error (device unplugged, interface down, bus shut down). Failed opens
    are retried with exponential backoff from ``backoff_min_s`` to ``backoff_max_s``;
    the thread never dies of a bus problem. ``on_samples`` and ``on_status`` run in
    the receive thread; ``on_status`` is called on every connect and disconnect so a
    short outage is reported even between two periodic diagnostics. ``handlers``:
    (arbitration id, extended) -> a callable that takes those data frames instead of
    the decoder (another device on the same bus: a torque sensor), in the same thread.
    """

    def __init__(self, open_bus: Callable[[], can.BusABC], decoder: MotorFrameDecoder,
                 on_samples: Callable[[list[CanSample]], None], *,
                 on_status: Callable[[BusStatus], None] | None = None,
                 handlers: Mapping[tuple[int, bool], Callable[[can.Message], None]]
                 | None = None,
                 backoff_min_s: float = 0.1, backoff_max_s: float = 2.0,
                 recv_timeout_s: float = 0.05) -> None:
        self._open_bus = open_bus
        self.decoder = decoder
        self._on_samples = on_samples
        self._on_status = on_status
        self._handlers = dict(handlers or {})
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self.recv_timeout_s = recv_timeout_s
        self.bus: can.BusABC | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._opens = 0
        self._bus_errors = 0
        self._error_frames = 0
        self._last_error = ""
        self._down_since: float | None = time.monotonic()
        self.lock = threading.Lock()  # held while feeding the decoder

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="can_rx", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (bounded wait) and shut the bus down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._close()

    def status(self) -> BusStatus:
        bus = self.bus
        if bus is None:
            state = "DISCONNECTED"
        else:
            try:
                state = bus.state.name
            except Exception:  # noqa: BLE001 - a dying bus may fail here too
                state = "UNKNOWN"
        return BusStatus(bus is not None, state, self._bus_errors, self._error_frames,
                         max(0, self._opens - 1), self._last_error, self._down_since)

    # -- thread -------------------------------------------------------------------
    def _run(self) -> None:
        backoff = self.backoff_min_s
        while not self._stop.is_set():
            if self.bus is None:
                try:
                    bus = self._open_bus()
                except Exception as exc:  # noqa: BLE001 - any driver error: retry later
                    self._fail(f"open failed: {exc}")
                    self._stop.wait(backoff)
                    backoff = min(2.0 * backoff, self.backoff_max_s)
                    continue
                with self.lock:
                    # frames before the outage share no sample with those after it
                    flushed = self.decoder.reset_stream()
                self.bus = bus
                self._opens += 1
                self._down_since = None
                backoff = self.backoff_min_s
                if flushed:
                    self._on_samples(flushed)
                self._notify()
            try:
                msg = self.bus.recv(self.recv_timeout_s)
            except Exception as exc:  # noqa: BLE001 - the bus went away under us
                self._fail(f"receive failed: {exc}")
                self._close()
                self._notify()
                continue
            if msg is None:
                continue
            if msg.is_error_frame:
                self._error_frames += 1
                self._bus_errors += 1
            elif self._handlers and not msg.is_remote_frame:
                handler = self._handlers.get((msg.arbitration_id, msg.is_extended_id))
                if handler is not None:
                    handler(msg)
                    continue
            with self.lock:
                samples = self.decoder.feed_message(msg)
            if samples:
                self._on_samples(samples)

    def _fail(self, message: str) -> None:
        self._bus_errors += 1
        self._last_error = message.splitlines()[0] if message else "error"
        if self._down_since is None:
            self._down_since = time.monotonic()

    def _close(self) -> None:
        bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - already gone
                pass

    def _notify(self) -> None:
        if self._on_status is not None:
            self._on_status(self.status())


#: What python-can's text readers raise on a line they cannot parse: ``split``
