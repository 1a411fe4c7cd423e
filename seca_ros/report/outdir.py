"""Output folders of INTERFACES.md: what seca writes into ``--out DIR`` and nothing else.

A folder that already holds report files or a bag is refused with one line unless
``--overwrite``; then only what seca itself writes there is replaced: the report files
(single run and campaign), the per-bag report folders of a campaign, the node logs of
``seca demo`` and, for the commands that write one, the whole ``bag/``. Anything else
a user put there (notes, their own bags, the input bag of ``seca analyze``) is never
touched. Used by ``seca simulate``, ``seca demo``, ``seca analyze`` and
``seca can-decode --out``.
"""

from __future__ import annotations

import argparse
import re
import shutil
from pathlib import Path

from seca_ros.errors import OutputDirError

# Report files of one run, every format seca can write (a CSV run replaces a stale
# Parquet file and the other way round, so a folder never mixes two runs).
REPORT_FILES = ("estimates.csv", "estimates.parquet", "estimates.png", "metrics.json")
CAMPAIGN_FILES = ("campaign.csv", "engagements.csv", "campaign.png")
LOG_FILES = ("logs/plant_sim.log", "logs/observer.log", "logs/recorder.log")
BAG_DIR = "bag"
PER_BAG_DIR = "bags"                     # campaign --per-bag: bags/<n>_<stem>/
_PER_BAG_NAME = re.compile(r"^\d+_.+")


class OutputExistsError(OutputDirError):
    """``--out`` holds seca output or a bag and ``--overwrite`` was not given: one line,
    exit status 2 (a SecaError)."""


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the report files (and bag) seca wrote in --out before; "
                             "nothing else there is touched")


def is_bag_dir(path: Path) -> bool:
    """A rosbag2 directory as seca writes one (metadata.yaml or .mcap files)."""
    return path.is_dir() and ((path / "metadata.yaml").exists() or any(path.glob("*.mcap")))


def _per_bag_dirs(out: Path) -> list[Path]:
    """Campaign per-bag folders (``bags/<n>_<stem>/``) holding seca report files."""
    root = out / PER_BAG_DIR
    if not root.is_dir():
        return []
    return sorted(d for d in root.iterdir() if d.is_dir() and _PER_BAG_NAME.match(d.name)
                  and any((d / f).exists() for f in REPORT_FILES))


def seca_output(out: Path) -> list[str]:
    """What of seca's output (or a bag) ``out`` already holds, as relative names."""
    if not out.is_dir():
        return []
    found = [f for f in (*REPORT_FILES, *CAMPAIGN_FILES) if (out / f).is_file()]
    if (out / BAG_DIR).exists():
        found.append(f"{BAG_DIR}/")
    found += [f"{PER_BAG_DIR}/{d.name}/" for d in _per_bag_dirs(out)]
    if is_bag_dir(out):
        found.append("a bag (metadata.yaml / .mcap)")
    return found


def prepare(out: str | Path, overwrite: bool, writes_bag: bool = False) -> Path:
    """Make ``out`` ready for a new report; :class:`OutputExistsError` if it holds seca
    output or a bag and ``overwrite`` is false.

    With ``overwrite`` the report files, campaign files, per-bag report folders and demo
    logs are removed first, and ``bag/`` too when ``writes_bag`` (the command writes a new
    one): a stale report or bag of another run never stays beside the new one. The input
    bag of ``seca analyze`` (``writes_bag`` false) is left alone.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"--out {out} is a file, not a folder")
    found = seca_output(out)
    if found and not overwrite:
        shown = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
        raise OutputExistsError(f"--out {out} already holds {shown}; pass --overwrite to "
                                f"replace seca's files there (nothing else is touched)")
    if found:
        for name in (*REPORT_FILES, *CAMPAIGN_FILES, *LOG_FILES):
            (out / name).unlink(missing_ok=True)
        for d in _per_bag_dirs(out):
            for name in REPORT_FILES:
                (d / name).unlink(missing_ok=True)
            _rmdir_if_empty(d)
        _rmdir_if_empty(out / PER_BAG_DIR)
        _rmdir_if_empty(out / "logs")
        if writes_bag and (out / BAG_DIR).exists():
            remove_bag(out / BAG_DIR)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:   # under a file, on a read-only or pseudo file system, ...
        raise OutputDirError(f"--out {out}: cannot create it ({exc.strerror or exc})") from None
    return out


def remove_bag(bag: Path) -> None:
    """Remove a bag seca wrote: the whole folder if it holds only a bag's files,
    else only those files (metadata.yaml, .mcap), keeping whatever else is there."""
    if not bag.is_dir():
        raise OutputExistsError(f"{bag} is not a bag folder; not touching it")
    others = [p for p in bag.iterdir() if not _bag_file(p)]
    if not others:
        shutil.rmtree(bag)
        return
    for p in bag.iterdir():
        if _bag_file(p):
            p.unlink()


def _bag_file(p: Path) -> bool:
    return p.is_file() and (p.name == "metadata.yaml" or p.suffix == ".mcap")


def prepare_bag(bag: str | Path, overwrite: bool) -> Path:
    """Make ``bag`` ready for a new bag (``seca can-decode --out BAG``): an existing bag
    there is refused unless ``overwrite``, which removes only its metadata.yaml and
    .mcap files."""
    bag = Path(bag)
    if bag.exists() and not bag.is_dir():
        raise OutputExistsError(f"--out {bag} is a file, not a bag folder")
    if is_bag_dir(bag):
        if not overwrite:
            raise OutputExistsError(f"--out {bag} already exists as a bag; pass --overwrite "
                                    f"to replace it (nothing else there is touched)")
        remove_bag(bag)
    return bag


def _rmdir_if_empty(d: Path) -> None:
    try:
        d.rmdir()
    except OSError:
        pass   # not empty (a user's file) or absent: leave it
