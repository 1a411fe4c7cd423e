"""What seca writes and removes (INTERFACES.md "Output folders"): the one owner.

Folder policy. A ``--out DIR`` that already holds report files or a bag is refused
with one line unless ``--overwrite``; then only what seca itself writes there is
replaced: the report files (single run and campaign), the per-bag report folders of
a campaign, the node logs of ``seca demo`` and, for the commands that write one, the
whole ``bag/``. Anything else a user put there (notes, their own bags, the input bag
of ``seca analyze``) is never touched. Used by ``seca simulate``, ``seca demo``,
``seca analyze`` and ``seca can-decode --out``.

Links. ``--out`` itself and the folders above it may be symbolic links: :func:`prepare`
resolves it once, at the start, and returns the real folder every later write uses. A
link at or below one of seca's names in it (a report file, ``logs/``, ``bag/``,
``bags/<n>_<stem>/``, a campaign file) is refused with one line
(:class:`OutputLinkError`) before anything is touched: nothing is ever removed or
written through a link. Removal works on the entry itself (``unlink`` of a name,
``shutil.rmtree``, which does not follow links, on folders seca made).

Files appear whole or not at all. Every output file is written to a unique temporary
name in its own folder (``.<name>.<random>.seca-tmp``, created exclusively as
``tempfile.mkstemp`` does, so a planted link at that name cannot redirect it) and
renamed over the final name only when complete (:func:`atomic_file`,
:func:`write_file_atomically`); a failure (a full disk, an exception, Ctrl-C) removes
the temporary file. A folder is made the same way (:func:`staged_dir`: the campaign's
per-bag report folders). A process killed with SIGKILL may leave a temporary name;
the next ``--overwrite`` of that folder removes it (:func:`remove_stale_temps`).

Single output files outside a report folder (``seca calibrate --out FILE``, the
observer's state file) use :func:`write_file_atomically` directly; it refuses a link
at the name and, without ``overwrite``, a name that exists (atomically: ``os.link``
of the finished file, which fails if the name appeared meanwhile).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from seca_ros.errors import OutputDirError

# Report files of one run, every format seca can write (a CSV run replaces a stale
# Parquet file and the other way round, so a folder never mixes two runs).
REPORT_FILES = ("estimates.csv", "estimates.parquet", "estimates.png", "metrics.json")
CAMPAIGN_FILES = ("campaign.csv", "engagements.csv", "campaign.png")
LOG_DIR = "logs"
LOG_FILES = ("logs/plant_sim.log", "logs/observer.log", "logs/recorder.log",
             "logs/live_view.log")
BAG_DIR = "bag"
PER_BAG_DIR = "bags"                     # campaign --per-bag: bags/<n>_<stem>/
BAG_FILE_SUFFIX = ".mcap"
METADATA_FILE = "metadata.yaml"
TMP_SUFFIX = ".seca-tmp"                 # .<name>.<random>.seca-tmp: ours, never a user's
_PER_BAG_NAME = re.compile(r"^\d+_.+")
_O_DIR = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0)


class OutputExistsError(OutputDirError):
    """``--out`` holds seca output or a bag and ``--overwrite`` was not given: one line,
    exit status 2 (a SecaError)."""


class OutputLinkError(OutputDirError):
    """A symbolic link where seca would write or remove: refused before anything is
    touched (one line, exit status 2)."""


class OutputWriteError(OutputDirError, OSError):
    """An output file that could not be written (a full disk, no permission): one line,
    exit status 2; no partial file is left. An ``OSError`` too, for callers that
    handled the plain one."""


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the report files (and bag) seca wrote in --out before; "
                             "nothing else there is touched")


# --- what is there -------------------------------------------------------------------

def _is_link(p: Path) -> bool:
    return os.path.islink(p)


def _is_real_dir(p: Path) -> bool:
    """A directory itself, not a link to one."""
    try:
        return stat.S_ISDIR(os.lstat(p).st_mode)
    except OSError:
        return False


def is_bag_dir(path: Path) -> bool:
    """A rosbag2 directory as seca writes one (metadata.yaml or .mcap files)."""
    return path.is_dir() and (os.path.lexists(path / METADATA_FILE)
                              or any(path.glob("*" + BAG_FILE_SUFFIX)))


def _per_bag_dirs(out: Path) -> list[Path]:
    """Campaign per-bag folders (``bags/<n>_<stem>/``) holding seca report files."""
    root = out / PER_BAG_DIR
    if not _is_real_dir(root):
        return []
    return sorted(d for d in root.iterdir() if _is_real_dir(d) and _PER_BAG_NAME.match(d.name)
                  and any(os.path.lexists(d / f) for f in REPORT_FILES))


def seca_output(out: Path) -> list[str]:
    """What of seca's output (or a bag) ``out`` already holds, as relative names."""
    if not out.is_dir():
        return []
    found = [f for f in (*REPORT_FILES, *CAMPAIGN_FILES, *LOG_FILES)
             if os.path.lexists(out / f)]
    if os.path.lexists(out / BAG_DIR):
        found.append(f"{BAG_DIR}/")
    found += [f"{PER_BAG_DIR}/{d.name}/" for d in _per_bag_dirs(out)]
    if is_bag_dir(out):
        found.append("a bag (metadata.yaml / .mcap)")
    return found


def _links_below(d: Path, rel: str) -> list[str]:
    """Links inside the real folder ``d`` (not followed), as ``rel/...`` names."""
    found = []
    for root, dirs, files in os.walk(d, followlinks=False):
        for name in (*dirs, *files):
            p = Path(root, name)
            if _is_link(p):
                found.append(f"{rel}/{p.relative_to(d)}")
    return sorted(found)


def output_links(out: Path, writes_bag: bool = True) -> list[str]:
    """Seca's names in ``out`` that are symbolic links or hold one (relative names):
    the report and campaign files, ``logs/``, ``bags/`` and its ``<n>_<stem>/``
    folders, and ``bag/`` when ``writes_bag``."""
    found = [f for f in (*REPORT_FILES, *CAMPAIGN_FILES) if _is_link(out / f)]
    dirs = [LOG_DIR, PER_BAG_DIR] + ([BAG_DIR] if writes_bag else [])
    for name in dirs:
        d = out / name
        if _is_link(d):
            found.append(f"{name}/")
        elif _is_real_dir(d) and name != PER_BAG_DIR:
            found += _links_below(d, name)
    root = out / PER_BAG_DIR
    if _is_real_dir(root):
        for d in sorted(root.iterdir()):
            if not _PER_BAG_NAME.match(d.name):
                continue
            rel = f"{PER_BAG_DIR}/{d.name}"
            if _is_link(d):
                found.append(rel + "/")
            elif _is_real_dir(d):
                found += _links_below(d, rel)
    return found


def _refuse_links(given: str | Path, links: list[str]) -> None:
    if links:
        shown = ", ".join(links[:3]) + (", ..." if len(links) > 3 else "")
        raise OutputLinkError(f"--out {given}: {shown} {'is a' if len(links) == 1 else 'are'}"
                              f" symbolic link{'s' if len(links) > 1 else ''}; seca never "
                              f"writes or removes through a link (remove it or pick another "
                              f"--out)")


# --- folders -------------------------------------------------------------------------

def resolve(out: str | Path) -> Path:
    """``out`` with every link in it resolved (``--out`` and the folders above it may
    be links); done once, at the start, so every later write goes to the same place."""
    return Path(os.path.realpath(out))


def prepare(out: str | Path, overwrite: bool, writes_bag: bool = False) -> Path:
    """Make ``out`` ready for a new report and return it resolved (write there);
    :class:`OutputExistsError` if it holds seca output or a bag and ``overwrite`` is
    false, :class:`OutputLinkError` if one of seca's names in it is a link.

    With ``overwrite`` the report files, campaign files, per-bag report folders and demo
    logs are removed first, and ``bag/`` too when ``writes_bag`` (the command writes a new
    one): a stale report or bag of another run never stays beside the new one. The input
    bag of ``seca analyze`` (``writes_bag`` false) is left alone.
    """
    given = out
    out = resolve(out)
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"--out {given} is a file, not a folder")
    if out.is_dir():
        _refuse_links(given, output_links(out, writes_bag))
    found = seca_output(out)
    if found and not overwrite:
        shown = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
        raise OutputExistsError(f"--out {given} already holds {shown}; pass --overwrite to "
                                f"replace seca's files there (nothing else is touched)")
    if found:
        _unlink_files(out, (*REPORT_FILES, *CAMPAIGN_FILES))
        _unlink_files(out / LOG_DIR, tuple(Path(f).name for f in LOG_FILES))
        for d in _per_bag_dirs(out):
            _unlink_files(d, REPORT_FILES)
            remove_stale_temps(d)
            _rmdir_if_empty(d)
        _rmdir_if_empty(out / PER_BAG_DIR)
        _rmdir_if_empty(out / LOG_DIR)
        if writes_bag and os.path.lexists(out / BAG_DIR):
            remove_bag(out / BAG_DIR)
    if overwrite and out.is_dir():
        remove_stale_temps(out)
        if _is_real_dir(out / PER_BAG_DIR):
            remove_stale_temps(out / PER_BAG_DIR)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:   # under a file, on a read-only or pseudo file system, ...
        raise OutputDirError(f"--out {given}: cannot create it ({exc.strerror or exc})") from None
    return out


def prepare_bag(bag: str | Path, overwrite: bool) -> Path:
    """Make ``bag`` ready for a new bag (``seca can-decode --out BAG``) and return it
    resolved: an existing bag there is refused unless ``overwrite``, which removes only
    its metadata.yaml and .mcap files; a link among them is refused."""
    given = bag
    bag = resolve(bag)
    if bag.exists() and not bag.is_dir():
        raise OutputExistsError(f"--out {given} is a file, not a bag folder")
    if bag.is_dir():
        _refuse_links(given, [p.name for p in sorted(bag.iterdir())
                              if _bag_name(p.name) and _is_link(p)])
    if is_bag_dir(bag):
        if not overwrite:
            raise OutputExistsError(f"--out {given} already exists as a bag; pass --overwrite "
                                    f"to replace it (nothing else there is touched)")
        remove_bag(bag)
    return bag


def remove_bag(bag: Path) -> None:
    """Remove a bag seca wrote: the whole folder if it holds only a bag's files,
    else only those files (metadata.yaml, .mcap), keeping whatever else is there.
    A link (the folder or a file in it) is refused, never followed."""
    if _is_link(bag):
        raise OutputLinkError(f"{bag} is a symbolic link; not touching it")
    if not _is_real_dir(bag):
        raise OutputExistsError(f"{bag} is not a bag folder; not touching it")
    entries = list(bag.iterdir())
    links = [p.name for p in entries if _is_link(p)]
    if links:
        raise OutputLinkError(f"{bag}: {', '.join(links[:3])} is a symbolic link; "
                              f"not touching the bag")
    others = [p for p in entries if not (_bag_name(p.name) or _is_temp(p.name))]
    if not others:
        remove_tree(bag)
        return
    _unlink_files(bag, tuple(p.name for p in entries if _bag_name(p.name) or _is_temp(p.name)))


def _bag_name(name: str) -> bool:
    return name == METADATA_FILE or name.endswith(BAG_FILE_SUFFIX)


def _is_temp(name: str) -> bool:
    return name.startswith(".") and name.endswith(TMP_SUFFIX)


def _unlink_files(d: Path, names: tuple[str, ...]) -> None:
    """Unlink the regular files ``names`` of the real folder ``d`` through a descriptor
    of ``d`` opened without following links: a folder swapped for a link meanwhile is
    an error (ELOOP), not a way into another folder. Absent names are skipped."""
    try:
        fd = os.open(d, _O_DIR)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputDirError(f"{d}: cannot open it as a folder ({exc.strerror or exc}); "
                             f"not touching it") from None
    try:
        for name in names:
            try:
                st = os.stat(name, dir_fd=fd, follow_symlinks=False)
            except FileNotFoundError:
                continue
            if stat.S_ISDIR(st.st_mode):
                raise OutputExistsError(f"{d / name} is a folder; not touching it")
            os.unlink(name, dir_fd=fd)      # a link would be removed itself, not followed
    finally:
        os.close(fd)


def remove_tree(path: Path, ignore_errors: bool = False) -> None:
    """Remove a folder seca made (a staged per-bag folder, a whole bag, a bag that
    failed) without following any link in it (``shutil.rmtree`` is symlink-attack
    resistant on Linux); a link at ``path`` itself is refused. ``ignore_errors``: as
    ``shutil.rmtree``'s, for clean-up while another error is on its way."""
    if _is_link(path):
        raise OutputLinkError(f"{path} is a symbolic link; not touching it")
    if _is_real_dir(path):
        shutil.rmtree(path, ignore_errors=ignore_errors)


def remove_stale_temps(d: Path) -> list[str]:
    """Remove the temporary names seca left in the real folder ``d`` (a process killed
    while writing); returns their names. Only names of seca's pattern are touched."""
    if not _is_real_dir(d):
        return []
    stale = [p for p in d.iterdir() if _is_temp(p.name)]
    for p in stale:
        if _is_real_dir(p):
            remove_tree(p)
        else:
            p.unlink()
    return [p.name for p in stale]


def _rmdir_if_empty(d: Path) -> None:
    if _is_link(d):
        return
    try:
        d.rmdir()
    except OSError:
        pass   # not empty (a user's file) or absent: leave it


class StagedDir:
    """The folder :func:`staged_dir` yields: write into ``path``; :meth:`discard` keeps
    it from appearing (a failed bag: no half report under the final name)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.keep = True

    def discard(self) -> None:
        self.keep = False


@contextlib.contextmanager
def staged_dir(final: str | Path) -> Iterator[StagedDir]:
    """A folder that appears whole or not at all: yields a fresh temporary folder
    beside ``final`` (``.<name>.<random>.seca-tmp``); when the block succeeds it is
    renamed to ``final``, else (an exception, or :meth:`StagedDir.discard`) removed.
    Where ``final`` is already a folder (a user's file kept in it by ``--overwrite``),
    each finished file is renamed into it instead, each whole. A link at ``final`` is
    refused."""
    final = Path(final)
    if _is_link(final):
        raise OutputLinkError(f"{final} is a symbolic link; not writing through it")
    final.parent.mkdir(parents=True, exist_ok=True)
    staged = StagedDir(Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=TMP_SUFFIX,
                                             dir=final.parent)))
    try:
        yield staged
        if not staged.keep:
            remove_tree(staged.path)
        else:
            publish_dir(staged.path, final)
    except BaseException:
        remove_tree(staged.path)
        raise


def staged_name(final: str | Path) -> Path:
    """The temporary name of a folder written by another process than the one that
    publishes it (a campaign worker writes ``bags/<n>_<stem>/`` there, the campaign's
    process renames it with :func:`publish_dir`): ``.<name>.<pid>.seca-tmp`` beside
    ``final``, this process's own, so the next ``--overwrite`` removes a leftover."""
    final = Path(final)
    return final.parent / f".{final.name}.{os.getpid()}{TMP_SUFFIX}"


def publish_dir(staged: Path, final: Path) -> None:
    """Give a whole folder written under a temporary name its final name: one rename;
    where ``final`` is already a folder (a user's file kept in it by ``--overwrite``),
    each file is renamed into it, each whole. A link at ``final`` is refused."""
    if _is_link(final):
        raise OutputLinkError(f"{final} is a symbolic link; not writing through it")
    if _is_real_dir(final):
        for entry in sorted(staged.iterdir()):
            os.replace(entry, final / entry.name)     # a name, never through a link
        staged.rmdir()
    else:
        os.rename(staged, final)


# --- files ---------------------------------------------------------------------------

def check_output_file(path: str | Path, overwrite: bool, what: str = "--out") -> Path:
    """Check a single output file before any work (``seca calibrate --out FILE``): a link
    or a folder there is refused, an existing file unless ``overwrite``."""
    path = Path(path)
    if _is_link(path):
        raise OutputLinkError(f"{what} {path} is a symbolic link; seca never writes "
                              f"through a link")
    if os.path.lexists(path):
        if not path.is_file():
            raise OutputExistsError(f"{what} {path} exists and is not a regular file")
        if not overwrite:
            raise OutputExistsError(f"{what} {path} already exists; pass --overwrite to "
                                    f"replace it")
    return path


@contextlib.contextmanager
def atomic_file(path: str | Path, overwrite: bool = True, fsync: bool = False,
                mode: int = 0o644) -> Iterator[BinaryIO]:
    """A binary file open on a unique temporary name in ``path``'s folder; when the
    block succeeds it is renamed over ``path`` (``os.replace``: a link at ``path`` is
    replaced, never followed; without ``overwrite`` ``os.link`` refuses an existing
    name), else removed. ``fsync``: the data (and the rename) reach the disk before it
    returns. A write that fails (ENOSPC, EACCES) is :class:`OutputWriteError`."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    except OSError as exc:
        raise OutputWriteError(f"cannot write {path}: {exc.strerror or exc}") from exc
    try:
        os.fchmod(fd, mode & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path, follow_symlinks=False)
            except FileExistsError:
                raise OutputExistsError(f"{path} already exists; pass --overwrite to replace "
                                        f"it") from None
            os.unlink(tmp)
        if fsync:
            _fsync_dir(path.parent)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, OutputDirError):
            raise OutputWriteError(f"cannot write {path}: {exc.strerror or exc}") from exc
        raise


class WriteAbandoned(OutputDirError):
    """Thrown into an :func:`atomic_file` by :func:`abandon` only (never raised out)."""


def abandon(ctx: contextlib.AbstractContextManager) -> None:
    """End an :func:`atomic_file` entered with ``__enter__`` (a file written chunk by
    chunk across calls) without putting the file in place: the run failed elsewhere, and
    its own error is the one the user sees."""
    err = WriteAbandoned("abandoned")
    try:
        ctx.__exit__(WriteAbandoned, err, None)
    except WriteAbandoned:
        pass


def write_file_atomically(path: str | Path, data: bytes | str, overwrite: bool = True,
                          fsync: bool = True) -> None:
    """Write ``data`` to ``path`` whole or not at all (:func:`atomic_file`); a link at
    ``path`` is refused. For single output files: ``seca calibrate --out FILE``, a
    bag's ``metadata.yaml``, the observer's state file."""
    path = Path(path)
    if _is_link(path):
        raise OutputLinkError(f"{path} is a symbolic link; seca never writes through a link")
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_file(path, overwrite=overwrite, fsync=fsync) as fh:
        fh.write(raw)


def open_new_file(path: str | Path) -> BinaryIO:
    """A new file for appending output as it comes (a node's log): created exclusively,
    so neither an existing file nor a link at ``path`` is written through."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        raise OutputWriteError(f"cannot create {path}: {exc.strerror or exc}") from exc
    return os.fdopen(fd, "wb")


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return                          # a folder that cannot be opened: the data is synced
    try:
        os.fsync(fd)
    except OSError:
        pass                            # some file systems refuse fsync on a folder
    finally:
        os.close(fd)


@functools.cache
def _umask() -> int:
    # mkstemp creates 0600; output files get the usual 0644 under the user's umask.
    # os.umask has no read-only form: read once (by the first file), not per file, as
    # other threads may create files meanwhile.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
