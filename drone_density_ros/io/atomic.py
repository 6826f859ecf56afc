"""Output files written whole or not at all: a temporary file in the same folder, flushed to disk, then renamed.

A reader (or a later run) sees either the previous file or the complete new one; when the
write fails -- a full disk, a read-only or vanished folder -- the temporary file is removed
and the ``OSError`` propagates, so nothing half-written is left behind. The temporary name
is hidden and keeps the file's suffix (``.summary.<random>.json``): tools that choose the
format by the suffix (``numpy.savez``, ``matplotlib``) write what the final name says.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import describe_os_error

__all__ = ['FILE_MODE', 'atomic_path', 'write_atomic', 'describe_write_error']


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


FILE_MODE = _file_mode()
"""Permissions of written files: 0666 minus the umask, as ``open()`` would create them."""


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, fsync: bool = True) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to, renamed onto ``path`` when the block ends normally.

    The temporary file exists (empty) when the block starts. On success it is fsynced (when
    ``fsync``), given :data:`FILE_MODE` and renamed onto ``path``; on any exception it is removed
    and the exception propagates.
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f'.{path.stem}.', suffix=path.suffix or '.tmp', dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if fsync:
            with open(tmp, 'rb+') as fp:
                os.fsync(fp.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_atomic(path: str | os.PathLike, data: str | bytes, fsync: bool = True) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` through :func:`atomic_path`; returns the path."""
    with atomic_path(path, fsync) as tmp:
        with open(tmp, 'wb') as fp:
            fp.write(data.encode('utf-8') if isinstance(data, str) else data)
    return Path(path)


def describe_write_error(err: OSError) -> str:
    """What went wrong, without the temporary file's name: ``No space left on device (errno 28 ENOSPC)``."""
    return describe_os_error(err, with_file=False)
