"""Atomic file writers: each file is written to a temporary file in the same folder, then
renamed over the target, so that a reader (or an interrupted run) sees the old file or the whole
new one, never half of it. And the output folder's checks before a run: created, writable,
room enough (:func:`prepare_output_folder`, :func:`check_free_space`)."""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.errors import OutputError


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Write through a temporary file in the same folder, then rename it over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        # mkstemp makes the file private (0600); give it the permissions of a normal file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_json(path: Path, data: Any) -> None:
    """Atomically write ``data`` as indented JSON."""
    atomic_write(path, lambda p: p.write_text(json.dumps(data, indent=2, default=str) + "\n"))


def write_npz(path: Path, arrays: dict[str, NDArray[Any]]) -> None:
    """Atomically write arrays as ``.npz`` (numpy's writer adds nothing to the name here)."""

    def write(p: Path) -> None:
        with open(p, "wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]

    atomic_write(path, write)


def prepare_output_folder(path: str | Path) -> Path:
    """Create the output folder ``path`` (and its parents) and check that files can be written
    in it, before anything moves.

    A file that is written, synced and removed is the check: it meets a read-only file system,
    missing permissions or a full disk as the run's files would. A folder whose permission bits
    let nobody write is refused too, even for a user the bits do not stop (root): the folder
    was marked read-only.

    Returns:
        The folder.

    Raises:
        OutputError: ``path`` is a file, lies under a file, cannot be created, is read-only,
            or a file cannot be written in it; the message names the path and why.
    """
    folder = Path(path)
    where = f"output folder {str(folder)!r}"
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{where} is a file, not a folder; give --out a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in [folder, *folder.parents] if p.exists() and not p.is_dir()),
                       None)
        what = f"{str(blocker)!r} is a file" if blocker is not None else "a parent is a file"
        raise OutputError(f"{where} cannot be created: {what}") from None
    except OSError as exc:
        raise OutputError(f"{where} cannot be created: {exc.strerror or exc}") from exc
    mode = folder.stat().st_mode
    if not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH):
        raise OutputError(f"{where} is read-only (mode {stat.filemode(mode)})")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{where} is not writable by this user")
    try:
        fd, probe = tempfile.mkstemp(prefix=".qpwipe-probe-", dir=folder)
        try:
            os.write(fd, b"qpwipe")
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        reason = "the disk is full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        raise OutputError(f"{where}: a file cannot be written in it: {reason}") from exc
    return folder


def check_free_space(path: Path, needed_bytes: int) -> None:
    """Raise :class:`~qpwipe.errors.OutputError` when the file system of ``path`` has less than
    ``needed_bytes`` free for this user."""
    try:
        info = os.statvfs(path)
    except OSError as exc:
        raise OutputError(f"cannot read the free space of {str(path)!r}: {exc}") from exc
    free = info.f_bavail * info.f_frsize
    if free < needed_bytes:
        raise OutputError(
            f"output folder {str(path)!r}: the run needs about {needed_bytes / 1e6:.1f} MB "
            f"(its log, streamed and then saved, and the figures) and only "
            f"{free / 1e6:.1f} MB are free"
        )
