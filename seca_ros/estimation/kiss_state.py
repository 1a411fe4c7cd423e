"""The learned kiss point on disk (``fusion.state_file``): what the observer node keeps
across restarts and ``seca analyze --kiss-state FILE`` starts from.

A small YAML mapping (JSON is valid YAML)::

    kiss_point_m: 0.0015123     # x̂kiss [m of plate travel]
    engagements: 12             # contact-gate openings seen when it was written
    stamp_ns: 1765731234000000000   # the sample at which it was learned

Written atomically (temporary file, then rename), so a node killed while writing
leaves the previous state, never half a file.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import yaml

from seca_ros.params import ParamError

# A kiss point outside this is not one of a clutch [m]: it is a corrupt file.
KISS_RANGE = (0.0, 0.1)


class KissStateError(ParamError):
    """A kiss-point state file that cannot be read or holds no valid kiss point."""


def load_kiss_state(path: str | Path, what: str = "fusion.state_file") -> float:
    """The kiss point [m] stored in ``path``; KissStateError (one line starting with
    ``what`` and the path) if it cannot be read or holds no valid kiss point."""
    p = Path(path)
    try:
        text = p.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not text"
        raise KissStateError(f"{what} {p}: cannot read it ({reason})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        line = f" at line {where.line + 1}" if where is not None else ""
        raise KissStateError(f"{what} {p}: not YAML/JSON{line}") from None
    if not isinstance(doc, dict):
        raise KissStateError(f"{what} {p}: expected a mapping with kiss_point_m (the "
                             f"observer's fusion.state_file), got {type(doc).__name__}")
    if "kiss_point_m" not in doc:
        raise KissStateError(f"{what} {p}: no kiss_point_m")
    value = doc["kiss_point_m"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value) or not KISS_RANGE[0] < value < KISS_RANGE[1]:
        raise KissStateError(f"{what} {p}: kiss_point_m must be a number in "
                             f"({KISS_RANGE[0]}, {KISS_RANGE[1]}) m, got {value!r}")
    return float(value)


def save_kiss_state(path: str | Path, kiss_point_m: float, engagements: int,
                    stamp_ns: int) -> None:
    """Write the state atomically (OSError if the folder is not writable)."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp")
    text = yaml.safe_dump({"kiss_point_m": float(kiss_point_m), "engagements": int(engagements),
                           "stamp_ns": int(stamp_ns)}, sort_keys=False)
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, p)
