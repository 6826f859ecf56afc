"""Find the MCAP file(s) of a bag given as a folder or a file, and tell complete files from cut ones."""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Any

from ..core.config_checks import ConfigError
from ..core.yaml_safe import BAG_METADATA_LIMITS, read_yaml_file
from .errors import BagReadError, describe_os_error
from .mcap_scan import MAGIC

__all__ = ['bag_files', 'read_metadata_yaml', 'metadata_or_none', 'has_footer']

_FOOTER_LENGTH = 20  # summary_start (8) + summary_offset_start (8) + summary_crc (4)


def metadata_or_none(path: str | os.PathLike) -> dict[str, Any] | None:
    """The metadata.yaml mapping when ``path`` is a bag folder with a readable one, else None (never raises)."""
    if not Path(path).is_dir():
        return None
    try:
        return read_metadata_yaml(path)
    except BagReadError:
        return None


def read_metadata_yaml(folder: str | os.PathLike) -> dict[str, Any] | None:
    """The ``rosbag2_bagfile_information`` mapping of ``<folder>/metadata.yaml``.

    Parameters
    ----------
    folder : str or os.PathLike
        A bag folder.

    Returns
    -------
    dict or None
        The mapping, or ``None`` when the folder has no ``metadata.yaml``.

    Raises
    ------
    BagReadError
        If the file exists but cannot be read or is not rosbag2 metadata.
    """
    path = Path(folder) / 'metadata.yaml'
    if not path.is_file():
        return None
    try:
        data = read_yaml_file(path, BAG_METADATA_LIMITS, source='metadata.yaml')
    except OSError as err:
        raise BagReadError(path, describe_os_error(err)) from None
    except ConfigError as err:
        raise BagReadError(path, str(err)) from None
    if not isinstance(data, dict) or not isinstance(data.get('rosbag2_bagfile_information'), dict):
        raise BagReadError(path, 'metadata.yaml has no rosbag2_bagfile_information mapping')
    return data['rosbag2_bagfile_information']


def bag_files(path: str | os.PathLike) -> list[Path]:
    """The MCAP files of a bag, in recording order.

    Parameters
    ----------
    path : str or os.PathLike
        A bag folder (its ``metadata.yaml`` lists the files; without one, every ``*.mcap`` in it,
        sorted) or a single ``.mcap`` file.

    Returns
    -------
    list of pathlib.Path
        Existing files (at least one).

    Raises
    ------
    BagReadError
        If the path does not exist, the folder holds no MCAP file, the metadata names a file that
        is missing, or the bag uses another storage (sqlite3).
    """
    p = Path(path)
    if not p.exists():
        raise BagReadError(p, 'no such file or directory')
    if not p.is_dir():
        return [p]
    try:
        meta = read_metadata_yaml(p)
    except BagReadError:
        meta = None  # a broken metadata.yaml must not hide the recorded data; list the folder instead
    if meta is not None:
        storage = meta.get('storage_identifier')
        if storage not in (None, 'mcap'):
            raise BagReadError(p, f'the bag uses storage {storage!r}; only MCAP bags are read here')
        names = [str(n) for n in meta.get('relative_file_paths') or []]
        files = [p / n if (p / n).exists() else p / Path(n).name for n in names]  # old bags prefix the folder
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagReadError(p, f'metadata.yaml lists files that do not exist: {missing}')
        if files:
            return files
    files = sorted(f for f in p.glob('*.mcap') if f.is_file())
    if not files:
        raise BagReadError(p, 'the directory contains no .mcap file (is it a bag folder?)')
    return files


def has_footer(path: str | os.PathLike) -> bool:
    """Whether an MCAP file ends with a footer record and the closing magic (cheap: reads 37 bytes).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file.

    Returns
    -------
    bool
        ``False`` for a file cut short (killed writer, full disk).

    Raises
    ------
    BagReadError
        If the file cannot be read or is not an MCAP file.
    """
    tail_len = 1 + 8 + _FOOTER_LENGTH + len(MAGIC)
    try:
        size = os.path.getsize(path)
        with open(path, 'rb') as f:
            head = f.read(len(MAGIC))
            if head != MAGIC:
                what = 'the file is empty' if not head else 'it does not start with the MCAP magic'
                raise BagReadError(path, f'not an MCAP file: {what}')
            if size < len(MAGIC) + tail_len:
                return False
            f.seek(size - tail_len)
            tail = f.read(tail_len)
    except OSError as err:
        raise BagReadError(path, describe_os_error(err)) from None
    opcode, length = struct.unpack('<BQ', tail[:9])
    return tail[-len(MAGIC):] == MAGIC and opcode == 0x02 and length == _FOOTER_LENGTH
