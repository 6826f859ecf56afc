"""The errors of the MCAP I/O layer: each names the path and the problem in plain words."""

from __future__ import annotations

import errno
import os

__all__ = ['BagError', 'BagWriteError', 'BagReadError', 'MessageDefinitionError', 'describe_os_error']


class BagError(Exception):
    """A bag could not be written or read.

    Parameters
    ----------
    path : str or os.PathLike
        The file or folder concerned.
    reason : str
        What went wrong, in words a user can act on.
    """

    action = 'access'

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path = os.fspath(path)
        self.reason = reason
        super().__init__(f'cannot {self.action} bag {self.path!r}: {reason}')


class BagWriteError(BagError):
    """Writing a bag failed (unwritable folder, full disk, closed writer, unknown topic, ...)."""

    action = 'write'


class BagReadError(BagError):
    """Reading a bag failed (missing file, not an MCAP file, truncated file, folder without MCAP, ...)."""

    action = 'read'


class MessageDefinitionError(LookupError):
    """The ``.msg`` definition or the type hash of a ROS message type cannot be found."""


def describe_os_error(err: OSError, with_file: bool = True) -> str:
    """A one-line description of an ``OSError``: the C library's words plus the file it concerns.

    Parameters
    ----------
    err : OSError
        The error to describe.
    with_file : bool
        Name the file (off where it is a temporary one).

    Returns
    -------
    str
        For example ``"No space left on device (errno 28 ENOSPC) on '/data/bag/bag_0.mcap'"``.
    """
    text = err.strerror or str(err) or type(err).__name__
    if err.errno is not None:
        text += f' (errno {err.errno} {errno.errorcode.get(err.errno, "?")})'
    if with_file and err.filename is not None:
        text += f' on {os.fspath(err.filename)!r}'
    return text
