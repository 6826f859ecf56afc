"""Read rosbag2 MCAP bags without ROS: decoded messages and per-topic summaries.

Decoding uses ``mcap`` + ``mcap-ros2-support`` (the ``ros2msg`` schema stored in the file), so
neither rclpy nor the message packages are needed. Every failure is a :class:`BagReadError`
naming the path and the problem. A file cut short (killed writer, full disk) is refused unless
``allow_truncated=True``, which reads the messages of its complete chunks;
:func:`~drone_density_ros.io.bag_check.check_bag` and
:func:`~drone_density_ros.io.bag_check.recover_bag` inspect and repair such files.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from .bag_check import CheckReport, check_bag, recover_bag
from .bag_files import bag_files, has_footer
from .decoding import decoder_cache
from .errors import BagReadError
from .mcap_scan import McapScanner

__all__ = ['BagMessage', 'read_bag', 'topic_summary', 'check_bag', 'recover_bag', 'CheckReport']

TRUNCATED_HINT = ('the file is truncated: it has no summary or footer (the writer was killed or the disk filled up); '
                  'check_bag() tells how much is readable, recover_bag() rewrites it as a complete bag, '
                  'read_bag(..., allow_truncated=True) reads its complete chunks')


class BagMessage(NamedTuple):
    """One decoded message of a bag.

    Attributes
    ----------
    topic : str
        Topic name.
    type_name : str
        ``pkg/msg/Type``.
    log_time_ns : int
        Receive (log) time [ns].
    msg : object
        The decoded message (attribute access like the ROS message, e.g. ``msg.header.stamp.sec``).
    """

    topic: str
    type_name: str
    log_time_ns: int
    msg: Any


def _open_checked(path: Path, allow_truncated: bool) -> bool:
    """Whether ``path`` is a complete MCAP file; raise if it is cut and that is not allowed."""
    complete = has_footer(path)
    if not complete and not allow_truncated:
        raise BagReadError(path, TRUNCATED_HINT)
    return complete


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None, *, allow_truncated: bool = False,
             log_time_order: bool = True) -> Iterator[BagMessage]:
    """Iterate over the decoded messages of a bag.

    Parameters
    ----------
    path : str or os.PathLike
        A bag folder or an ``.mcap`` file.
    topics : iterable of str, optional
        Only these topics.
    allow_truncated : bool
        Read a cut file's complete chunks (in file order) instead of refusing it.
    log_time_order : bool
        Yield a complete file's messages in log-time order (``False``: file order).

    Returns
    -------
    iterator of BagMessage
        ``(topic, type_name, log_time_ns, msg)`` tuples.

    Raises
    ------
    BagReadError
        At the call, for a missing path, a folder without MCAP, a file that is not MCAP or is
        truncated (unless allowed); during iteration, for a record or message that cannot be decoded.
    """
    files = bag_files(path)
    complete = [_open_checked(f, allow_truncated) for f in files]
    wanted = None if topics is None else {topics} if isinstance(topics, str) else set(topics)
    return _iterate(files, complete, wanted, log_time_order)


def _iterate(files: list[Path], complete: list[bool], topics: set[str] | None, log_time_order: bool) -> Iterator[BagMessage]:
    """The generator behind :func:`read_bag`."""
    for path, whole in zip(files, complete):
        if whole:
            yield from _read_complete(path, topics, log_time_order)
        else:
            yield from _read_scanned(path, topics)


def _read_complete(path: Path, topics: set[str] | None, log_time_order: bool) -> Iterator[BagMessage]:
    """Decoded messages of a complete file through the mcap seeking reader (uses the indexes)."""
    try:
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            profile = reader.get_header().profile
            if profile != 'ros2':
                raise BagReadError(path, f'the MCAP profile is {profile!r}, not ros2')
            for schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=None if topics is None else sorted(topics), log_time_order=log_time_order):
                yield BagMessage(channel.topic, schema.name if schema else '', message.log_time, decoded)
    except BagReadError:
        raise
    except Exception as err:  # the library raises many kinds; report them uniformly
        raise BagReadError(path, f'{type(err).__name__}: {err}') from None


def _read_scanned(path: Path, topics: set[str] | None) -> Iterator[BagMessage]:
    """Decoded messages of the complete chunks of a cut file, in file order."""
    decode = decoder_cache()
    for schema, channel, message in McapScanner(path).messages():
        if topics is not None and channel.topic not in topics:
            continue
        try:
            decoded = decode(schema, channel, message)
        except Exception as err:
            raise BagReadError(path, f'message on {channel.topic!r} at log time {message.log_time} '
                                     f'cannot be decoded: {err}') from None
        yield BagMessage(channel.topic, schema.name if schema else '', message.log_time, decoded)


def topic_summary(path: str | os.PathLike, *, allow_truncated: bool = False) -> dict[str, tuple[str, int]]:
    """Type and message count of every topic of a bag.

    Parameters
    ----------
    path : str or os.PathLike
        A bag folder or an ``.mcap`` file.
    allow_truncated : bool
        For a cut file, count the messages of its complete chunks instead of refusing it.

    Returns
    -------
    dict
        ``{topic: (type_name, count)}``, topics with no message included.

    Raises
    ------
    BagReadError
        As :func:`read_bag`.
    """
    out: dict[str, tuple[str, int]] = {}

    def add(topic: str, type_name: str, count: int) -> None:
        out[topic] = (type_name, out.get(topic, (type_name, 0))[1] + count)

    for f in bag_files(path):
        if _open_checked(f, allow_truncated) and _add_from_summary(f, add):
            continue
        scanner = McapScanner(f)
        counts: dict[int, int] = {}
        for _, channel, _ in scanner.messages():
            counts[channel.id] = counts.get(channel.id, 0) + 1
        for cid, channel in scanner.state.channels.items():
            schema = scanner.state.schemas.get(channel.schema_id)
            add(channel.topic, schema.name if schema else '', counts.get(cid, 0))
    return out


def _add_from_summary(path: Path, add: Callable[[str, str, int], None]) -> bool:
    """Counts from a complete file's summary statistics; ``False`` if it has none."""
    try:
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
    except Exception as err:
        raise BagReadError(path, f'the summary section cannot be read: {type(err).__name__}: {err}') from None
    if summary is None or summary.statistics is None:
        return False
    for cid, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        add(channel.topic, schema.name if schema else '', summary.statistics.channel_message_counts.get(cid, 0))
    return True

