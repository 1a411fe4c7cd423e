"""What is one bag, and which files make it up (INTERFACES.md, "What is one bag").

One bag is a ``.mcap`` file; a directory with ``metadata.yaml``; or a directory
without it whose ``.mcap`` files share one stem (``<stem>_<n>.mcap``, a recorder
that died before writing ``metadata.yaml``). Any other directory is searched for
bags. The files of a bag directory are *every* ``.mcap`` in it, not only those
``metadata.yaml`` lists: a recorder killed while splitting leaves an open file
the metadata does not name yet.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from seca_ros import inputs
from seca_ros.io.bag.errors import BagError
from seca_ros.io.bag.metadata import (
    METADATA_FILE,
    STORAGE_IDENTIFIER,
    listed_files,
    read_metadata_yaml,
)

_SPLIT = re.compile(r"^(?P<stem>.+)_(?P<n>\d+)\.mcap$")


def split_key(p: Path) -> tuple[int, str]:
    """Order of the files of one bag: by split index ``<stem>_<n>``, then name."""
    m = _SPLIT.match(p.name)
    return (int(m.group("n")) if m else -1, p.name)


def _mcaps(directory: Path) -> list[Path]:
    try:
        return sorted((p for p in directory.glob("*.mcap") if p.is_file()), key=split_key)
    except OSError:
        return []


def is_bag_dir(directory: Path) -> bool:
    """A directory that is one bag: it has ``metadata.yaml``, or ``.mcap`` files of one stem."""
    if (directory / METADATA_FILE).is_file():
        return True
    files = _mcaps(directory)
    stems = {m.group("stem") if (m := _SPLIT.match(p.name)) else None for p in files}
    return bool(files) and None not in stems and len(stems) == 1


def find_bags(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Every bag named by ``paths`` (files and directories as given, searched where a
    directory is not itself one bag), in order, each once. A path that does not
    exist or holds no bag raises :class:`BagError` naming it."""
    out: list[Path] = []
    seen: set[Path] = set()

    def add(p: Path) -> None:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            out.append(p)

    def search(directory: Path) -> int:
        if is_bag_dir(directory):
            add(directory)
            return 1
        found = 0
        try:
            children = sorted(directory.iterdir(), key=lambda c: c.name)
        except OSError as exc:
            raise BagError(f"{directory}: cannot list ({exc.strerror or exc})") from exc
        for child in children:
            if child.is_dir():
                found += search(child)
            elif child.suffix == ".mcap" and child.is_file():
                add(child)
                found += 1
        return found

    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise BagError(f"{p}: no such file or directory")
        if p.is_file():
            if p.suffix != ".mcap":
                raise BagError(f"{p} is not a bag (expected a rosbag2 directory or an .mcap file)")
            add(p)
        elif search(p) == 0:
            raise BagError(f"{p} is not a bag and holds none (no metadata.yaml, no .mcap file)")
    return out


@dataclass
class BagFiles:
    """The ``.mcap`` files of one bag in split order, its metadata when readable,
    and what is odd about them (warnings, one line each)."""

    path: Path
    files: list[Path]
    metadata: dict[str, Any] | None = None
    warnings: list[str] = field(default_factory=list)


def bag_files(path: str | os.PathLike[str]) -> BagFiles:
    """The files of the one bag at ``path``; :class:`BagError` if it is not one bag
    or holds no ``.mcap`` file."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    inputs.check_bag_path(path, "bag", BagError)   # a FIFO or a device: refused unopened
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path} is not a bag (expected a rosbag2 directory or an .mcap file)")
        return BagFiles(path, [path])
    if not is_bag_dir(path):
        bags = find_bags([path])
        if len(bags) != 1:
            names = ", ".join(str(b.relative_to(path)) for b in bags[:3])
            raise BagError(
                f"{path} is not one bag: it holds {len(bags)} ({names}{', ...' if len(bags) > 3 else ''})"  # noqa: E501
            )
        return bag_files(bags[0])
    result = BagFiles(path, _mcaps(path))
    info, problem = read_metadata_yaml(path)
    if problem:
        result.warnings.append(problem)
    if info is not None:
        storage = info.get("storage_identifier", STORAGE_IDENTIFIER)
        if storage != STORAGE_IDENTIFIER and not result.files:
            raise BagError(f"bag {path} uses storage {storage!r}, not mcap")
        listed = listed_files(info)
        if listed is None:
            result.warnings.append(
                f"{path / METADATA_FILE}: no list of files (relative_file_paths); using the .mcap files"  # noqa: E501
            )
        else:
            present = {p.name for p in result.files}
            missing = [n for n in listed if n not in present]
            extra = [p.name for p in result.files if p.name not in set(listed)]
            if missing:
                result.warnings.append(
                    f"bag {path}: {len(missing)} file(s) listed in metadata.yaml are missing: "
                    + ", ".join(missing)
                )
            if extra:
                result.warnings.append(
                    f"bag {path}: {len(extra)} file(s) not listed in metadata.yaml read too "
                    f"(recorder died while splitting?): {', '.join(extra)}"
                )
        result.metadata = info
    if not result.files:
        raise BagError(f"bag {path} has no .mcap file")
    return result
