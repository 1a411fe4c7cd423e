"""A run of the rig as a bag and back: the seca topics of INTERFACES.md written with
:class:`~seca_ros.io.bag.BagWriter`, and read into stamp-aligned columns with
:class:`~seca_ros.io.bag.BagReader`. Used by ``seca simulate`` (write), ``seca demo``
and ``seca analyze`` (read)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seca_ros import topics as T
from seca_ros.io import cdr
from seca_ros.io.bag import BagError, BagReader, BagWriter, qos_profile_yaml
from seca_ros.io.samples import MotorChunk

# The kiss-point topics are latched (transient-local, keep-last 1), as the nodes offer them.
LATCHED_QOS = qos_profile_yaml(durability="transient_local", depth=1)


class RunDataError(BagError):
    """The bag is readable but not a seca run (no motor state, wrong type, no joint)."""


class NothingUsableError(RunDataError):
    """No motor-state sample the estimator accepts (INTERFACES.md "Nothing usable")."""


class RunBagWriter:
    """A run's bag written chunk by chunk: motor state, truth (if the run has it),
    a torque sensor's reading (if any) and the estimates (if given) per sample, the
    latched kiss points whenever they change. Log time = the sample stamp (what a
    recorder on the same clock would see, without latency). What a run carries is fixed
    by its first chunk (``run`` has ``theta_m``, ``omega_m``, ``u_volts`` and optionally
    ``tau_load``, ``clutch_torque``, ``normal_force``, ``kiss_point``,
    ``reference_clutch``; ``est`` is a BatchResult). A context manager: closed on
    success, aborted (no bag left) on an exception."""

    def __init__(self, path: str | Path, compression: str = "zstd") -> None:
        self.path, self.compression = path, compression
        self.bag: BagWriter | None = None
        self.messages = 0
        self._last_kiss = {T.TRUTH_KISS: None, T.FUSED_KISS: None}

    def _open(self, run, est) -> None:
        self.has_truth = getattr(run, "tau_load", None) is not None
        self.has_reference = getattr(run, "reference_clutch", None) is not None
        self.has_truth_kiss = self.has_truth and getattr(run, "kiss_point", None) is not None
        self.has_est = est is not None
        self.fused = self.has_est and getattr(est, "fused_load", None) is not None
        self.sigma = self.fused and getattr(est, "fused_clutch_sigma", None) is not None
        bag = self.bag = BagWriter(self.path, compression=self.compression)
        bag.__enter__()
        bag.add_topic(T.MOTOR_STATE, T.JOINT_STATE)
        if self.has_truth:
            bag.add_topic(T.TRUTH_LOAD, T.WRENCH_STAMPED)
            bag.add_topic(T.TRUTH_CLUTCH, T.WRENCH_STAMPED)
        if self.has_truth_kiss:
            bag.add_topic(T.TRUTH_KISS, T.POINT_STAMPED, LATCHED_QOS)
        if self.has_reference:
            bag.add_topic(T.REFERENCE_CLUTCH, T.WRENCH_STAMPED)
        if self.has_est:
            for topic in T.ESTIMATE_TOPICS:
                bag.add_topic(topic, T.WRENCH_STAMPED)
        if self.fused:
            for topic in T.FUSED_TOPICS:
                if topic != T.FUSED_SIGMA or self.sigma:
                    bag.add_topic(topic, T.WRENCH_STAMPED)
            bag.add_topic(T.FUSED_KISS, T.POINT_STAMPED, LATCHED_QOS)

    def _latch(self, topic: str, value: float, stamp: int) -> int:
        # published at start and whenever it changes, as the nodes do
        if value == self._last_kiss[topic] or not np.isfinite(value):
            return 0
        self._last_kiss[topic] = value
        self.bag.write(self.bag.topics[topic], stamp, cdr.encode_point_stamped(
            stamp, T.CLUTCH_FRAME, (float(value), 0.0, 0.0)))
        return 1

    def write(self, stamps_ns: np.ndarray, run, est=None) -> None:
        """The next samples (``stamps_ns`` [ns], one per row of ``run`` and ``est``)."""
        if self.bag is None:
            self._open(run, est)
        bag, n = self.bag, 0
        conn = bag.topics  # topic -> the Connection add_topic returned
        joint = [T.MOTOR_JOINT]
        ws = cdr.encode_wrench_stamped
        reference = getattr(run, "reference_clutch", None) if self.has_reference else None
        truth_kiss = run.kiss_point if self.has_truth_kiss else None
        sigma = est.fused_clutch_sigma if self.sigma else None
        for k, stamp in enumerate(np.asarray(stamps_ns, dtype=np.int64).tolist()):
            bag.write(conn[T.MOTOR_STATE], stamp, cdr.encode_joint_state(
                stamp, T.MOTOR_FRAME, joint, [float(run.theta_m[k])], [float(run.omega_m[k])],
                [float(run.u_volts[k])]))
            n += 1
            if self.has_truth:
                bag.write(conn[T.TRUTH_LOAD], stamp, ws(stamp, T.MOTOR_FRAME,
                                          torque=(0.0, 0.0, float(run.tau_load[k]))))
                bag.write(conn[T.TRUTH_CLUTCH], stamp, ws(stamp, T.CLUTCH_FRAME,
                                            force=(0.0, 0.0, float(run.normal_force[k])),
                                            torque=(0.0, 0.0, float(run.clutch_torque[k]))))
                n += 2
                if truth_kiss is not None:
                    n += self._latch(T.TRUTH_KISS, float(truth_kiss[k]), stamp)
            if reference is not None:
                bag.write(conn[T.REFERENCE_CLUTCH], stamp, ws(stamp, T.CLUTCH_FRAME,
                                                 torque=(0.0, 0.0, float(reference[k]))))
                n += 1
            if self.fused and np.isfinite(est.fused_load[k]):
                bag.write(conn[T.FUSED_LOAD], stamp, ws(stamp, T.MOTOR_FRAME,
                                           torque=(0.0, 0.0, float(est.fused_load[k]))))
                bag.write(conn[T.FUSED_CLUTCH], stamp, ws(stamp, T.CLUTCH_FRAME,
                                             force=(0.0, 0.0, float(est.fused_normal_force[k])),
                                             torque=(0.0, 0.0, float(est.fused_clutch[k]))))
                n += 2 + self._latch(T.FUSED_KISS, float(est.kiss_hat[k]), stamp)
                if sigma is not None:
                    bag.write(conn[T.FUSED_SIGMA], stamp, ws(
                        stamp, T.CLUTCH_FRAME,
                        force=(0.0, 0.0, float(est.fused_normal_force_sigma[k])),
                        torque=(0.0, 0.0, float(sigma[k]))))
                    n += 1
            if self.has_est and np.isfinite(est.rise_load[k]):
                for topic, tau, tc, fn in (
                        (T.RISE_LOAD, est.rise_load[k], None, None),
                        (T.PI_LOAD, est.pi_load[k], None, None),
                        (T.RISE_CLUTCH, None, est.rise_clutch[k], est.rise_normal_force[k]),
                        (T.PI_CLUTCH, None, est.pi_clutch[k], est.pi_normal_force[k])):
                    if tau is not None:
                        data = ws(stamp, T.MOTOR_FRAME, torque=(0.0, 0.0, float(tau)))
                    else:
                        data = ws(stamp, T.CLUTCH_FRAME, force=(0.0, 0.0, float(fn)),
                                  torque=(0.0, 0.0, float(tc)))
                    bag.write(conn[topic], stamp, data)
                    n += 1
        self.messages += n

    def __enter__(self) -> RunBagWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        bag, self.bag = self.bag, None
        if bag is not None:
            bag.__exit__(exc_type, exc, tb)


def write_run_bag(path: str | Path, stamps_ns: np.ndarray, run, est=None,
                  compression: str = "zstd") -> int:
    """A whole run's bag (:class:`RunBagWriter`, one chunk); returns the number of
    messages written."""
    with RunBagWriter(path, compression) as w:
        w.write(stamps_ns, run, est)
    return w.messages


# Samples per chunk: the pipeline's working set is about 1 kB a sample of the chunk (the
# estimates, the report's columns, the CSV text being formatted): 4 MB here. Larger
# chunks left the allocator's arenas growing for the first few hundred thousand samples
# (65,536: 280 bytes/sample from a 30 s to a 300 s bag; 4,096: 49, bench/bench_memory.py);
# the per-chunk work (about a millisecond) is a fraction of the chunk's.
CHUNK_SAMPLES = 4_096
# [ns of header stamps] how far a topic's messages may trail the others in the bag: a
# stalled observer that catches up, or a publisher process starved of CPU, is recorded
# late while the recorder closes short chunks of the others meanwhile (seen: 240 ms
# behind a 106 ms chunk). A reliable stream's history holds 1 s (nodes/qos.py), so a
# longer lag loses messages at the reader anyway; 5 s keeps 5 s of samples in memory.
LATE_NS = 5_000_000_000


# Why a motor-state message gave no sample (RunData.skipped), as the warning words them.
SKIP_NO_JOINT, SKIP_SHORT, SKIP_UNDECODABLE = "no_joint", "short_arrays", "undecodable"
SKIP_WORDS = {SKIP_NO_JOINT: f"without joint '{T.MOTOR_JOINT}'",
              SKIP_SHORT: "with position, velocity or effort shorter than the names",
              SKIP_UNDECODABLE: "not decodable as JointState"}


@dataclass
class RunData:
    """Motor-state samples of a bag in header-stamp order (the stamp is the sample time,
    INTERFACES.md; log times only break ties), with every other seca topic aligned to
    them by header stamp (NaN where a sample has no such message): a whole run in
    memory, :func:`iter_run_chunks` joined (:func:`read_run`)."""

    stamps_ns: np.ndarray
    theta_m: np.ndarray
    omega_m: np.ndarray
    u_volts: np.ndarray
    invalid: int                               # messages that gave no sample (sum of skipped)
    aligned: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)   # SKIP_* -> messages

    def get(self, key: str) -> np.ndarray | None:
        return self.aligned.get(key)


# (topic, which field) -> key in the aligned columns
_WRENCH_FIELDS = {
    T.TRUTH_LOAD: (("truth_load", "tz"),),
    T.TRUTH_CLUTCH: (("truth_clutch", "tz"), ("truth_normal_force", "fz")),
    T.RISE_LOAD: (("rise_load", "tz"),),
    T.PI_LOAD: (("pi_load", "tz"),),
    T.RISE_CLUTCH: (("rise_clutch", "tz"), ("rise_normal_force", "fz")),
    T.PI_CLUTCH: (("pi_clutch", "tz"), ("pi_normal_force", "fz")),
    T.FUSED_LOAD: (("fused_load", "tz"),),
    T.FUSED_CLUTCH: (("fused_clutch", "tz"), ("fused_normal_force", "fz")),
    T.FUSED_SIGMA: (("fused_clutch_sigma", "tz"), ("fused_normal_force_sigma", "fz")),
    T.REFERENCE_CLUTCH: (("reference_clutch", "tz"),),
}
# latched PointStamped topics -> key; their value holds from its stamp on
_POINT_FIELDS = {T.TRUTH_KISS: (("truth_kiss", "x"),), T.FUSED_KISS: (("kiss_hat", "x"),)}
# where a field sits among the message's doubles (force then torque; the point)
_VECTOR_INDEX = {
    T.WRENCH_STAMPED: {"fx": 0, "fy": 1, "fz": 2, "tx": 3, "ty": 4, "tz": 5},
    T.POINT_STAMPED: {"x": 0, "y": 1, "z": 2},
}


def _alignment(reader: BagReader, reference_topic: str = T.REFERENCE_CLUTCH
               ) -> dict[str, tuple[str, bool, list[tuple[str, int]]]]:
    """topic -> (type, hold, [(key, index among its doubles)]) of every topic of the
    alignment tables that the bag has with the table's type; ``reference_clutch`` from
    ``reference_topic`` (``seca calibrate --reference-topic``)."""
    wrench = {t: e for t, e in _WRENCH_FIELDS.items() if t != T.REFERENCE_CLUTCH}
    wrench[reference_topic] = (*wrench.get(reference_topic, ()),
                               *_WRENCH_FIELDS[T.REFERENCE_CLUTCH])
    out = {}
    for table, msgtype, hold in ((wrench, T.WRENCH_STAMPED, False),
                                 (_POINT_FIELDS, T.POINT_STAMPED, True)):
        for topic, entries in table.items():
            info = reader.topics.get(topic)
            if info is not None and info.msgtype == msgtype:
                out[topic] = (msgtype, hold, [(key, _VECTOR_INDEX[msgtype][fld])
                                              for key, fld in entries])
    return out


def _exact_rows(payloads: list[tuple[int, bytes]], skipped: dict[str, int]):
    """Slow path for one chunk: decode every message exactly; valid = has the joint with
    all three values (NaN included: it must reach the estimator, rejected and counted
    there, as live); ``skipped`` counts the others by reason (SKIP_*)."""
    stamps, pos, vel, eff, logs, valid = [], [], [], [], [], []
    for log_t, data in payloads:
        ok, row, js = False, (np.nan, np.nan, np.nan), None
        try:
            js = cdr.decode_joint_state(data)
        except cdr.CdrError:
            skipped[SKIP_UNDECODABLE] += 1
        else:
            names = list(js.names)
            if T.MOTOR_JOINT not in names:
                skipped[SKIP_NO_JOINT] += 1
            else:
                i = names.index(T.MOTOR_JOINT)
                if min(len(js.position), len(js.velocity), len(js.effort)) <= i:
                    skipped[SKIP_SHORT] += 1
                else:
                    row, ok = (js.position[i], js.velocity[i], js.effort[i]), True
        stamps.append(js.stamp_ns if ok else 0)
        pos.append(row[0])
        vel.append(row[1])
        eff.append(row[2])
        logs.append(log_t)
        valid.append(ok)
    return (np.array(stamps, dtype=np.int64), np.array(pos, float), np.array(vel, float),
            np.array(eff, float), np.array(logs, dtype=np.int64), np.array(valid, bool))


def _cat(parts: list[np.ndarray], empty: np.ndarray) -> np.ndarray:
    if not parts:
        return empty
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


class RunChunks:
    """The motor-state samples of a seca bag as :class:`MotorChunk` blocks of ``size``
    samples, read one MCAP chunk at a time (memory bounded by a few
    chunks, whatever the bag's length); ``extra`` holds every other seca topic aligned
    by header stamp (:data:`keys`; NaN where a sample has no such message; the latched
    kiss points hold their value from their stamp on).

    Samples are taken in header-stamp order (the stamp is the sample time; log times
    only order equal stamps): a sample is handed on once a chunk read holds no stamp
    earlier than :data:`LATE_NS` after it (a topic may trail the others by that much in
    the file; a message later than that is too late: a motor sample is then out of
    order, rejected and counted by the estimator as live, a topic's value is missing).
    After the iteration: ``invalid``, ``skipped`` (messages that gave no sample, by
    reason), ``messages``, ``warnings`` (what the reader could not read).

    Opening: :class:`RunDataError`/:class:`BagError` with one line if it is not a seca
    bag; the end of the iteration raises :class:`RunDataError` if the topic had no
    message, or none with the joint."""

    def __init__(self, path: str | Path, motor_topic: str = T.MOTOR_STATE,
                 size: int = CHUNK_SAMPLES, with_topics: bool = True,
                 reference_topic: str = T.REFERENCE_CLUTCH) -> None:
        p = Path(path)
        if not p.exists():
            raise BagError(f"no such bag: {p}")
        self.path, self.topic, self.size = p, motor_topic, int(size)
        self.reader = BagReader(p)
        info = self.reader.topics.get(motor_topic)
        if info is None:
            raise RunDataError(f"bag {p} has no {motor_topic} topic "
                               f"(topics: {', '.join(sorted(self.reader.topics)) or 'none'})")
        if info.msgtype != T.JOINT_STATE:
            raise RunDataError(f"{motor_topic} in {p} is {info.msgtype}, not {T.JOINT_STATE}")
        self.expected = int(info.count)          # messages the bag announces
        self.alignment = _alignment(self.reader, reference_topic) if with_topics else {}
        self.keys = [key for _t, (_ty, _h, entries) in self.alignment.items()
                     for key, _i in entries]
        self.invalid = self.messages = 0
        self.skipped = dict.fromkeys(SKIP_WORDS, 0)
        self.warnings: list[str] = []

    def __iter__(self) -> Iterator[MotorChunk]:
        fields = {t: [i for _k, i in a[2]] for t, a in self.alignment.items()}
        self._motor: list[tuple[np.ndarray, ...]] = []
        self._topics: dict[str, list[tuple[np.ndarray, ...]]] = {t: [] for t in fields}
        self._held: dict[str, tuple[np.ndarray, ...] | None] = dict.fromkeys(fields)
        self._out: list[MotorChunk] = []
        self._ready = 0
        valid_seen = 0
        for cc in self.reader.chunk_columns(self.topic, T.MOTOR_JOINT, fields):
            low = []
            rows = self._motor_rows(cc)
            if rows is not None:
                valid_seen += len(rows[0])
                if len(rows[0]):
                    self._motor.append(rows)
                    low.append(int(rows[0].min()))
            for name, (log_t, stamps, values) in cc.stamped.items():
                self._topics[name].append((stamps, log_t, values))
                low.append(int(stamps.min()))
            if low:
                yield from self._release(min(low) - LATE_NS)
        self.warnings = list(self.reader.warnings)
        if self.messages == 0:
            raise RunDataError(f"{self.topic} in {self.path} has no messages")
        if valid_seen == 0:
            raise RunDataError(f"{self.topic} in {self.path}: no message has joint "
                               f"'{T.MOTOR_JOINT}' with position, velocity and effort")
        yield from self._release(None)

    def _motor_rows(self, cc):
        """(stamps, θ, ω, u, log times) of the chunk's valid samples, None if none."""
        parts = cc.joint_states
        if not parts:
            return None
        n = sum(len(b.stamp_ns) for _l, b in parts)
        self.messages += n
        if all(b.valid.all() for _l, b in parts):
            cols = [_cat([getattr(b, k) for _l, b in parts], None)
                    for k in ("stamp_ns", "position", "velocity", "effort")]
            return (*cols, _cat([np.asarray(lg, np.int64) for lg, _b in parts], None))
        # The fast decoder marks both "no such joint" and "NaN value" invalid; a NaN
        # sample must reach the estimator (rejected and counted there, as live).
        stamps, pos, vel, eff, logs, valid = _exact_rows(cc.motor_payloads(), self.skipped)
        self.invalid += int(np.count_nonzero(~valid))
        return stamps[valid], pos[valid], vel[valid], eff[valid], logs[valid]

    def _release(self, below: int | None) -> Iterator[MotorChunk]:
        """Hand on the samples stamped before ``below`` (None: all), in stamp order, with
        the topics aligned; then the chunks of ``size`` that are complete."""
        if self._motor:
            m = [_cat([r[i] for r in self._motor], None) for i in range(5)]
            go = np.ones(len(m[0]), bool) if below is None else m[0] < below
            if go.any():
                keep = ~go
                self._motor = [tuple(c[keep] for c in m)] if keep.any() else []
                stamps, th, om, u, logs = (c[go] for c in m)
                order = np.lexsort((logs, stamps))      # stable: file order breaks ties
                stamps, th, om, u, logs = (c[order] for c in (stamps, th, om, u, logs))
                extra = self._aligned(stamps, below)
                self._out.append(MotorChunk(stamps, th, om, u, extra))
                self._ready += len(stamps)
            elif below is not None:
                self._drop_topics(below)
        while self._ready >= self.size or (below is None and self._ready):
            yield self._take(min(self.size, self._ready))

    def _take(self, n: int) -> MotorChunk:
        parts, got = [], 0
        while got < n:
            c = self._out[0]
            k = min(n - got, len(c))
            parts.append(MotorChunk(c.stamps_ns[:k], c.theta_m[:k], c.omega_m[:k],
                                    c.u_volts[:k], {key: v[:k] for key, v in c.extra.items()}))
            if k == len(c):
                self._out.pop(0)
            else:
                self._out[0] = MotorChunk(c.stamps_ns[k:], c.theta_m[k:], c.omega_m[k:],
                                          c.u_volts[k:],
                                          {key: v[k:] for key, v in c.extra.items()})
            got += k
        self._ready -= n
        if len(parts) == 1:
            return parts[0]
        return MotorChunk(*(np.concatenate([getattr(p, a) for p in parts]) for a in
                            ("stamps_ns", "theta_m", "omega_m", "u_volts")),
                          {key: np.concatenate([p.extra[key] for p in parts])
                           for key in parts[0].extra})

    def _aligned(self, stamps: np.ndarray, below: int | None) -> dict[str, np.ndarray]:
        """Each topic's values at ``stamps``: the first message of each stamp (NaN where
        none), or for a latched topic the last value stamped at or before it (NaN before
        the first); the messages stamped before ``below`` are then let go."""
        out = {}
        for topic, (_type, hold, entries) in self.alignment.items():
            st, lg, vals = self._pending(topic, below)
            held = self._held[topic]
            if hold and held is not None:
                st, lg, vals = (np.concatenate([h, x]) for h, x in zip(held, (st, lg, vals),
                                                                      strict=True))
            order = np.lexsort((lg, st))
            st, lg, vals = st[order], lg[order], vals[order]
            got = np.full((len(stamps), len(entries)), np.nan)
            if len(st):
                if hold:
                    idx = np.searchsorted(st, stamps, side="right") - 1
                    ok = idx >= 0
                    self._held[topic] = (st[-1:], lg[-1:], vals[-1:])
                else:
                    idx = np.searchsorted(st, stamps)
                    ok = idx < len(st)
                    ok[ok] &= st[idx[ok]] == stamps[ok]
                got[ok] = vals[idx[ok]]
            for j, (key, _i) in enumerate(entries):
                out[key] = got[:, j]
        return out

    def _pending(self, topic: str, below: int | None):
        """The topic's messages stamped before ``below`` (all: None), taken out of the
        pending ones; (stamps, log times, values)."""
        parts = self._topics[topic]
        width = len(self.alignment[topic][2])
        st = _cat([p[0] for p in parts], np.zeros(0, np.int64))
        lg = _cat([p[1] for p in parts], np.zeros(0, np.int64))
        vals = _cat([p[2] for p in parts], np.zeros((0, width)))
        if below is None:
            self._topics[topic] = []
            return st, lg, vals
        now = st < below
        rest = ~now
        self._topics[topic] = [(st[rest], lg[rest], vals[rest])] if rest.any() else []
        return st[now], lg[now], vals[now]

    def _drop_topics(self, below: int) -> None:
        """Messages stamped before ``below`` with no sample left to meet: let go (a
        latched topic's last one is kept as its held value)."""
        for topic, (_type, hold, _entries) in self.alignment.items():
            st, lg, vals = self._pending(topic, below)
            if hold and len(st):
                held = self._held[topic]
                if held is not None:
                    st, lg, vals = (np.concatenate([h, x]) for h, x in
                                    zip(held, (st, lg, vals), strict=True))
                last = np.lexsort((lg, st))[-1]
                self._held[topic] = (st[last:last + 1], lg[last:last + 1], vals[last:last + 1])


class RunDataChunks:
    """A run already in memory (a decoded CAN log) in chunks, with the counts
    :class:`RunChunks` gives of a bag: what the streaming analysis reads either way."""

    def __init__(self, run: RunData, size: int = CHUNK_SAMPLES) -> None:
        self.run, self.size = run, size
        self.expected = len(run.stamps_ns) + run.invalid
        self.keys = list(run.aligned)
        self.invalid, self.skipped, self.warnings = run.invalid, dict(run.skipped), run.warnings

    def __iter__(self) -> Iterator[MotorChunk]:
        r = self.run
        for a in range(0, len(r.stamps_ns), self.size):
            b = a + self.size
            yield MotorChunk(r.stamps_ns[a:b], r.theta_m[a:b], r.omega_m[a:b], r.u_volts[a:b],
                           {k: v[a:b] for k, v in r.aligned.items()})


def iter_run_chunks(path: str | Path, topic: str = T.MOTOR_STATE, size: int = CHUNK_SAMPLES,
                    with_topics: bool = True,
                    reference_topic: str = T.REFERENCE_CLUTCH) -> RunChunks:
    """A bag's motor-state samples as MotorChunks of ``size`` samples, the other seca
    topics aligned in ``extra`` (:class:`RunChunks`: iterate it; its counts after)."""
    return RunChunks(path, topic, size, with_topics, reference_topic)


def read_run(path: str | Path, motor_topic: str = T.MOTOR_STATE,
             with_topics: bool = True, reference_topic: str = T.REFERENCE_CLUTCH) -> RunData:
    """A whole seca bag in memory (:func:`iter_run_chunks` joined); :class:`RunDataError`
    /:class:`BagError` with one line if it is not one. ``reference_topic``: where the
    measured clutch torque (``reference_clutch``) is."""
    chunks = iter_run_chunks(path, motor_topic, CHUNK_SAMPLES, with_topics, reference_topic)
    parts = list(chunks)
    cols = [np.concatenate([getattr(c, a) for c in parts])
            for a in ("stamps_ns", "theta_m", "omega_m", "u_volts")]
    aligned = {k: np.concatenate([c.extra[k] for c in parts]) for k in chunks.keys}
    return RunData(*cols, chunks.invalid, aligned, chunks.warnings, chunks.skipped)


def _plural(n: int, one: str) -> str:
    return f"{n:,} {one}" + ("" if n == 1 else "s")


def check_usable(samples: int, invalid: int, skipped: dict[str, int], counts: dict[str, int],
                 topic: str, bag: str) -> str | None:
    """INTERFACES.md "Nothing usable" and "Some samples skipped" for the estimator's
    ``counts`` (``nonfinite``, ``out_of_order``) over a run of ``samples`` samples, of
    which ``invalid`` messages gave none (``skipped``: by reason).

    Fewer than two accepted samples is nothing usable (no interval to integrate over:
    all non-finite, or header stamps that never increase): :class:`NothingUsableError`,
    one line. Otherwise the ``warning`` text with the counts by reason if any message or
    sample was skipped, else None.
    """
    total = samples + invalid
    reasons = [f"{c:,} {SKIP_WORDS[k]}" for k, c in skipped.items() if c]
    if counts.get("nonfinite"):
        reasons.append(f"{counts['nonfinite']:,} non-finite")
    if counts.get("out_of_order"):
        reasons.append(f"{counts['out_of_order']:,} with a header stamp not after the "
                       f"previous sample's")
    accepted = samples - counts.get("nonfinite", 0) - counts.get("out_of_order", 0)
    if accepted < 2:
        raise NothingUsableError(
            f"{bag}: nothing usable on {topic}: {_plural(accepted, 'sample')} accepted of "
            f"{_plural(total, 'message')} ({'; '.join(reasons) or 'too few'})")
    if not reasons:
        return None
    return (f"{total - accepted:,} of {_plural(total, 'motor-state message')} skipped: "
            + "; ".join(reasons))
