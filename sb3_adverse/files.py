"""Writing a finished file where the user asked, without losing what is there: the one move that the learner's
``save``, the CLI's pictures and the benchmarks' results files share."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path


def file_in_the_way(paths: Iterable[Path]) -> Path | None:
    """The first of ``paths`` (a path, then the folders above it) that exists, when it is a file rather than a
    folder: making the folders below it would fail as "exists". None where there is none."""
    above = next((p for p in paths if p.exists()), None)
    return above if above is not None and not above.is_dir() else None


def write_new(path: Path, write: Callable[[str], None], overwrite: bool, suffix: str = ".tmp") -> None:
    """Have ``write`` write the whole file to a temporary path beside ``path`` (ending in ``suffix``, for writers
    that choose the format by it), then :func:`publish` it there; the temporary file goes in any case. Raises
    what ``write`` raises, and ``publish``'s ``FileExistsError`` and ``PermissionError``. A symbolic link at
    ``path`` is written through, as ``open`` would: the file it points to is the one written, and the link stays."""
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(handle)
    try:
        write(tmp)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    publish(tmp, path, overwrite)


def read_only(path: Path) -> bool:
    """Whether ``path`` says "do not replace": no write permission for this user, or no write bit at all, which
    holds root back too."""
    return not os.access(path, os.W_OK) or not path.stat().st_mode & 0o222


def publish(tmp: str | os.PathLike, path: Path, overwrite: bool) -> None:
    """Move the finished file ``tmp`` onto ``path``, and remove ``tmp`` in any case.

    A file it replaces keeps its mode; a new one gets the mode the umask gives new files (as ``open`` would),
    not a temporary file's 0600. Without ``overwrite`` it creates ``path`` only if nobody has (an atomic link),
    else raises ``FileExistsError``. With ``overwrite`` it still never replaces a read-only file (no write
    permission for this user, or no write bit at all, which holds root back too): ``os.replace`` would ignore
    the permission, so it raises ``PermissionError``. The messages are the caller's to write.
    """
    try:
        try:
            mode = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            mask = os.umask(0)
            os.umask(mask)
            mode = 0o666 & ~mask
        os.chmod(tmp, mode)
        if not overwrite:
            os.link(tmp, path)  # creates path only if it does not exist, atomically
        elif path.exists() and read_only(path):
            raise PermissionError(str(path))
        else:
            os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
