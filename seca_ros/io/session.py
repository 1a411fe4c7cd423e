"""A run of the rig as a bag and back: the seca topics of INTERFACES.md written with
:class:`~seca_ros.io.bag.BagWriter`, and read into stamp-aligned columns with
:class:`~seca_ros.io.bag.BagReader`. Used by ``seca simulate`` (write), ``seca demo``
and ``seca analyze`` (read)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seca_ros import topics as T
from seca_ros.io import cdr
from seca_ros.io.bag import BagError, BagReader, BagWriter, qos_profile_yaml

# The kiss-point topics are latched (transient-local, keep-last 1), as the nodes offer them.
LATCHED_QOS = qos_profile_yaml(durability="transient_local", depth=1)


class RunDataError(BagError):
    """The bag is readable but not a seca run (no motor state, wrong type, no joint)."""


class NothingUsableError(RunDataError):
    """No motor-state sample the estimator accepts (INTERFACES.md "Nothing usable")."""


def write_run_bag(path: str | Path, stamps_ns: np.ndarray, run, est=None,
                  compression: str = "zstd") -> int:
    """Write motor state, truth (if ``run`` has it) and estimates (if given) per sample.

    ``run`` has ``theta_m``, ``omega_m``, ``u_volts`` and optionally ``tau_load``,
    ``clutch_torque``, ``normal_force``; ``est`` is a BatchResult. Log time = the
    sample stamp (what a recorder on the same clock would see, without latency).
    Returns the number of messages written.
    """
    has_truth = getattr(run, "tau_load", None) is not None
    reference = getattr(run, "reference_clutch", None)      # a torque sensor's Tc, if any
    truth_kiss = getattr(run, "kiss_point", None) if has_truth else None
    fused = est is not None and getattr(est, "fused_load", None) is not None
    sigma = getattr(est, "fused_clutch_sigma", None) if fused else None   # σ(T̂c), if any
    with BagWriter(path, compression=compression) as bag:
        bag.add_topic(T.MOTOR_STATE, T.JOINT_STATE)
        if has_truth:
            bag.add_topic(T.TRUTH_LOAD, T.WRENCH_STAMPED)
            bag.add_topic(T.TRUTH_CLUTCH, T.WRENCH_STAMPED)
        if truth_kiss is not None:
            bag.add_topic(T.TRUTH_KISS, T.POINT_STAMPED, LATCHED_QOS)
        if reference is not None:
            bag.add_topic(T.REFERENCE_CLUTCH, T.WRENCH_STAMPED)
        if est is not None:
            for topic in T.ESTIMATE_TOPICS:
                bag.add_topic(topic, T.WRENCH_STAMPED)
        if fused:
            for topic in T.FUSED_TOPICS:
                if topic != T.FUSED_SIGMA or sigma is not None:
                    bag.add_topic(topic, T.WRENCH_STAMPED)
            bag.add_topic(T.FUSED_KISS, T.POINT_STAMPED, LATCHED_QOS)
        conn = bag.topics  # topic -> the Connection add_topic returned
        last_kiss = {T.TRUTH_KISS: None, T.FUSED_KISS: None}

        def latch(topic: str, value: float, stamp: int) -> int:
            # published at start and whenever it changes, as the nodes do
            if value == last_kiss[topic] or not np.isfinite(value):
                return 0
            last_kiss[topic] = value
            bag.write(conn[topic], stamp, cdr.encode_point_stamped(stamp, T.CLUTCH_FRAME,
                                                      (float(value), 0.0, 0.0)))
            return 1
        n = 0
        joint = [T.MOTOR_JOINT]
        ws = cdr.encode_wrench_stamped
        for k, stamp in enumerate(np.asarray(stamps_ns, dtype=np.int64).tolist()):
            bag.write(conn[T.MOTOR_STATE], stamp, cdr.encode_joint_state(
                stamp, T.MOTOR_FRAME, joint, [float(run.theta_m[k])], [float(run.omega_m[k])],
                [float(run.u_volts[k])]))
            n += 1
            if has_truth:
                bag.write(conn[T.TRUTH_LOAD], stamp, ws(stamp, T.MOTOR_FRAME,
                                          torque=(0.0, 0.0, float(run.tau_load[k]))))
                bag.write(conn[T.TRUTH_CLUTCH], stamp, ws(stamp, T.CLUTCH_FRAME,
                                            force=(0.0, 0.0, float(run.normal_force[k])),
                                            torque=(0.0, 0.0, float(run.clutch_torque[k]))))
                n += 2
                if truth_kiss is not None:
                    n += latch(T.TRUTH_KISS, float(truth_kiss[k]), stamp)
            if reference is not None:
                bag.write(conn[T.REFERENCE_CLUTCH], stamp, ws(stamp, T.CLUTCH_FRAME,
                                                 torque=(0.0, 0.0, float(reference[k]))))
                n += 1
            if fused and np.isfinite(est.fused_load[k]):
                bag.write(conn[T.FUSED_LOAD], stamp, ws(stamp, T.MOTOR_FRAME,
                                           torque=(0.0, 0.0, float(est.fused_load[k]))))
                bag.write(conn[T.FUSED_CLUTCH], stamp, ws(stamp, T.CLUTCH_FRAME,
                                             force=(0.0, 0.0, float(est.fused_normal_force[k])),
                                             torque=(0.0, 0.0, float(est.fused_clutch[k]))))
                n += 2 + latch(T.FUSED_KISS, float(est.kiss_hat[k]), stamp)
                if sigma is not None:
                    bag.write(conn[T.FUSED_SIGMA], stamp, ws(
                        stamp, T.CLUTCH_FRAME,
                        force=(0.0, 0.0, float(est.fused_normal_force_sigma[k])),
                        torque=(0.0, 0.0, float(sigma[k]))))
                    n += 1
            if est is not None and np.isfinite(est.rise_load[k]):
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
    return n


# Why a motor-state message gave no sample (RunData.skipped), as the warning words them.
SKIP_NO_JOINT, SKIP_SHORT, SKIP_UNDECODABLE = "no_joint", "short_arrays", "undecodable"
SKIP_WORDS = {SKIP_NO_JOINT: f"without joint '{T.MOTOR_JOINT}'",
              SKIP_SHORT: "with position, velocity or effort shorter than the names",
              SKIP_UNDECODABLE: "not decodable as JointState"}


@dataclass
class RunData:
    """Motor-state samples of a bag in header-stamp order (the stamp is the sample time,
    INTERFACES.md; log times only break ties), with every other seca topic aligned to
    them by header stamp (NaN where a sample has no such message)."""

    stamps_ns: np.ndarray
    theta_m: np.ndarray
    omega_m: np.ndarray
    u_volts: np.ndarray
    log_time_ns: np.ndarray
    invalid: int                               # messages that gave no sample (sum of skipped)
    aligned: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)   # SKIP_* -> messages

    def get(self, key: str) -> np.ndarray | None:
        return self.aligned.get(key)


# (topic, which field) -> key in RunData.aligned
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


def _at_stamps(stamps: np.ndarray, msg_stamps: np.ndarray, values: np.ndarray,
               hold: bool = False) -> np.ndarray:
    """Values at the motor stamps: the first message of each stamp (NaN where none), or
    with ``hold`` the last value stamped at or before it (latched topics; NaN before the
    first)."""
    out = np.full(len(stamps), np.nan)
    if len(msg_stamps) == 0:
        return out
    order = np.argsort(msg_stamps, kind="stable")
    ms, mv = msg_stamps[order], values[order]
    if hold:
        idx = np.searchsorted(ms, stamps, side="right") - 1
        ok = idx >= 0
    else:
        idx = np.searchsorted(ms, stamps)
        ok = idx < len(ms)
        ok[ok] &= ms[idx[ok]] == stamps[ok]
    out[ok] = mv[idx[ok]]
    return out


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


def _align_topics(run: RunData, alignment: dict, columns: dict) -> None:
    """The decoded topics (:meth:`BagReader.run_columns`) at the motor stamps. A message
    that does not decode is skipped, as one that is not there."""
    for topic, (stamps, values) in columns.items():
        _type, hold, entries = alignment[topic]
        for j, (key, _index) in enumerate(entries):
            run.aligned[key] = _at_stamps(run.stamps_ns, stamps, values[:, j], hold=hold)


def _exact_rows(reader: BagReader, topic: str, skipped: dict[str, int]):
    """Slow path: decode every message exactly; valid = has the joint with all three
    values; ``skipped`` counts the others by reason (SKIP_*)."""
    stamps, pos, vel, eff, logs, valid = [], [], [], [], [], []
    for _conn, log_t, data, _pub in reader.messages([topic]):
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


def read_run(path: str | Path, motor_topic: str = T.MOTOR_STATE,
             with_topics: bool = True, reference_topic: str = T.REFERENCE_CLUTCH) -> RunData:
    """Read a seca bag; :class:`RunDataError`/:class:`BagError` with one line if it is not
    one. ``reference_topic``: where the measured clutch torque (``reference_clutch``) is."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"no such bag: {p}")
    reader = BagReader(p)
    info = reader.topics.get(motor_topic)
    if info is None:
        raise RunDataError(f"bag {p} has no {motor_topic} topic "
                           f"(topics: {', '.join(sorted(reader.topics)) or 'none'})")
    if info.msgtype != T.JOINT_STATE:
        raise RunDataError(f"{motor_topic} in {p} is {info.msgtype}, not {T.JOINT_STATE}")
    # every topic in one pass over the bag: motor state and the aligned topics' columns
    alignment = _alignment(reader, reference_topic) if with_topics else {}
    batch, log_ns, columns = reader.run_columns(
        motor_topic, T.MOTOR_JOINT, {t: [i for _k, i in a[2]] for t, a in alignment.items()})
    if len(batch) == 0:
        raise RunDataError(f"{motor_topic} in {p} has no messages")
    valid = batch.valid
    stamps, pos, vel, eff, logs = (batch.stamp_ns, batch.position, batch.velocity,
                                   batch.effort, log_ns)
    skipped = dict.fromkeys(SKIP_WORDS, 0)
    if not valid.all():
        # The fast decoder marks both "no such joint" and "NaN value" invalid; a NaN
        # sample must reach the estimator (rejected and counted there, as live).
        stamps, pos, vel, eff, logs, valid = _exact_rows(reader, motor_topic, skipped)
    if not valid.any():
        raise RunDataError(f"{motor_topic} in {p}: no message has joint '{T.MOTOR_JOINT}' "
                           f"with position, velocity and effort")
    stamps, pos, vel, eff, logs = (a[valid] for a in (stamps, pos, vel, eff, logs))
    if np.any(stamps[1:] < stamps[:-1]):
        # The header stamp is the sample time: samples are taken in stamp order, the
        # log (receive) time only orders equal stamps, so a bag whose log times run
        # backwards or jump is estimated as its samples were taken; a repeated stamp
        # is still rejected by the estimator, as live.
        order = np.argsort(stamps, kind="stable")
        stamps, pos, vel, eff, logs = (a[order] for a in (stamps, pos, vel, eff, logs))
    run = RunData(stamps, pos, vel, eff, logs, int(np.count_nonzero(~valid)),
                  skipped=skipped)
    _align_topics(run, alignment, columns)
    run.warnings = list(reader.warnings)
    return run


def _plural(n: int, one: str) -> str:
    return f"{n:,} {one}" + ("" if n == 1 else "s")


def check_usable(run: RunData, counts: dict[str, int], topic: str, bag: str) -> str | None:
    """INTERFACES.md "Nothing usable" and "Some samples skipped" for the estimator's
    ``counts`` (``nonfinite``, ``out_of_order``) over ``run``.

    Fewer than two accepted samples is nothing usable (no interval to integrate over:
    all non-finite, or header stamps that never increase): :class:`NothingUsableError`,
    one line. Otherwise the ``warning`` text with the counts by reason if any message or
    sample was skipped, else None.
    """
    total = len(run.stamps_ns) + run.invalid
    reasons = [f"{c:,} {SKIP_WORDS[k]}" for k, c in run.skipped.items() if c]
    if counts.get("nonfinite"):
        reasons.append(f"{counts['nonfinite']:,} non-finite")
    if counts.get("out_of_order"):
        reasons.append(f"{counts['out_of_order']:,} with a header stamp not after the "
                       f"previous sample's")
    accepted = len(run.stamps_ns) - counts.get("nonfinite", 0) - counts.get("out_of_order", 0)
    if accepted < 2:
        raise NothingUsableError(
            f"{bag}: nothing usable on {topic}: {_plural(accepted, 'sample')} accepted of "
            f"{_plural(total, 'message')} ({'; '.join(reasons) or 'too few'})")
    if not reasons:
        return None
    return (f"{total - accepted:,} of {_plural(total, 'motor-state message')} skipped: "
            + "; ".join(reasons))
