"""Write rosbag2-compatible MCAP bags (one ``<name>/<name>_0.mcap`` + ``metadata.yaml``) without ROS.

The layout is what rosbag2's MCAP storage plugin writes on ROS 2 Jazzy
(``rosbag2_storage_mcap/src/mcap_storage.cpp``): profile ``ros2``; one schema per type, named
``pkg/msg/Type``, encoding ``ros2msg``; one channel per topic with message encoding ``cdr`` and
channel metadata ``offered_qos_profiles`` (a YAML string) and ``topic_type_hash``; chunk, message
and metadata indexes, statistics and summary offsets; a ``rosbag2`` metadata record written at
close whose ``serialized_metadata`` is the bag's metadata YAML. Chunks are zstd-compressed (the
plugin's ``zstd_*`` presets; its bare default is uncompressed).

Durability: a chunk is closed and flushed to the operating system when it reaches
``chunk_size`` bytes or when its oldest message is older than ``max_chunk_age_s`` seconds of wall
time (checked on every :meth:`BagWriter.write` and by :meth:`BagWriter.flush_if_due`, which a
recorder calls from a timer). A process killed with SIGKILL therefore loses at most the open
chunk; everything before it stays readable (see :func:`drone_density_ros.io.bag_check.check_bag`).
``metadata.yaml`` is written at open, rewritten when topics are added and after flushes (at most
once per ``metadata_interval_s``, with the counts of the flushed messages) and finally at close.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, IndexType, Writer
from mcap.writer import __version__ as MCAP_VERSION

from .bag_metadata import ROS_DISTRO, TopicRecord, bag_metadata, write_metadata_file
from .errors import BagWriteError, describe_os_error
from .msg_defs import schema_text, split_type_name, type_hash
from .qos import qos_profiles as _qos_profiles
from .qos import serialize_qos_profiles
from .rosbag2_yaml import dump

__all__ = ['BagWriter', 'LIBRARY', 'DEFAULT_CHUNK_SIZE']

DEFAULT_CHUNK_SIZE = 256 * 1024
"""Bytes of (uncompressed) message data after which a chunk is closed."""

_MESSAGE_OVERHEAD = 31
"""Bytes an MCAP Message record adds to its payload (opcode, length, channel, sequence, 2 times)."""


LIBRARY = f'drone_density_ros; mcap-python/{MCAP_VERSION}'
"""The MCAP header's library string: this package and the mcap writer underneath (rosbag2 writes libmcap's)."""


class BagWriter:
    """A rosbag2-compatible MCAP bag being written.

    Parameters
    ----------
    folder : str or os.PathLike
        The bag folder to create; the MCAP file is ``<folder>/<basename>_0.mcap``. It must not
        exist or be an empty directory (like ``ros2 bag record``, a bag is never overwritten).
    chunk_size : int
        Close a chunk once its messages add up to this many bytes.
    max_chunk_age_s : float
        Close a chunk once its oldest message is this many seconds (wall time) old.
    metadata_interval_s : float
        Minimum wall time between two provisional rewrites of ``metadata.yaml`` after flushes.
    fsync : bool
        Also ``fsync`` the MCAP file after every flushed chunk (survives power loss, not only a
        killed process; costs a disk sync per chunk).
    custom_data : dict of str to str, optional
        rosbag2's ``custom_data`` for ``metadata.yaml``.
    ros_distro : str
        Distribution written to the metadata.
    clock : callable
        Wall clock in seconds for the chunk age (``time.monotonic``).

    Raises
    ------
    BagWriteError
        At once if the folder exists and is not empty, cannot be created, or the file or
        ``metadata.yaml`` cannot be written (permissions, full disk, ...).

    Examples
    --------
    >>> with BagWriter('/tmp/run1') as bag:                                # doctest: +SKIP
    ...     bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    ...     bag.write('/clock', serialize_message(clock_msg), log_time_ns=t_ns)
    """

    def __init__(self, folder: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE, max_chunk_age_s: float = 1.0,
                 metadata_interval_s: float = 1.0, fsync: bool = False, custom_data: dict[str, str] | None = None,
                 ros_distro: str = ROS_DISTRO, clock: Callable[[], float] = time.monotonic):
        self.folder = Path(folder)
        if not self.folder.name or self.folder.name in ('.', '..'):
            raise BagWriteError(folder, 'the bag folder needs a name (the MCAP file is called <name>_0.mcap)')
        if chunk_size <= 0 or max_chunk_age_s <= 0:
            raise ValueError(f'chunk_size ({chunk_size}) and max_chunk_age_s ({max_chunk_age_s}) must be positive')
        self.file_name = f'{self.folder.name}_0.mcap'
        self.path = self.folder / self.file_name
        self.chunk_size = int(chunk_size)
        self.max_chunk_age_s = float(max_chunk_age_s)
        self.metadata_interval_s = float(metadata_interval_s)
        self.fsync = bool(fsync)
        self.custom_data = dict(custom_data or {})
        self.ros_distro = ros_distro
        self._clock = clock
        self._lock = threading.RLock()
        self._topics: dict[str, TopicRecord] = {}
        self._channel_ids: dict[str, int] = {}
        self._topic_of_channel: dict[int, str] = {}
        self._schema_ids: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._span: tuple[int, int] | None = None
        self._durable_counts: dict[str, int] = {}
        self._durable_span: tuple[int, int] | None = None
        self._chunk_bytes = 0
        self._chunk_opened_at: float | None = None
        self._last_metadata_write = -float('inf')
        self._stream = None
        self.error: BagWriteError | None = None
        self.closed = False
        self._open()

    # -- opening ---------------------------------------------------------------------------------

    def _open(self) -> None:
        """Create the folder and the file, write the MCAP header and a provisional metadata.yaml."""
        if self.folder.exists() or self.folder.is_symlink():
            if not self.folder.is_dir():
                raise BagWriteError(self.folder, 'the path exists and is not a directory')
            try:
                entries = sorted(p.name for p in self.folder.iterdir())
            except OSError as err:
                raise BagWriteError(self.folder, describe_os_error(err)) from err
            if entries:
                raise BagWriteError(self.folder, f'the folder exists and is not empty ({", ".join(entries[:5])}); '
                                                 'a bag is never overwritten, choose a new folder')
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path, 'xb')
            self._mcap = Writer(self._stream, chunk_size=2**62, compression=CompressionType.ZSTD,
                                index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                                use_chunking=True, use_statistics=True, use_summary_offsets=True, enable_crcs=True)
            self._mcap.start(profile='ros2', library=LIBRARY)
            self._stream.flush()
            self._write_metadata(durable=True)
        except OSError as err:
            self._abandon()
            raise BagWriteError(self.folder, describe_os_error(err)) from err

    def _abandon(self) -> None:
        """Close the file descriptor after a failure, keeping whatever reached the disk."""
        if self._stream is not None:
            try:
                self._stream.close()
            except OSError:
                pass

    # -- topics ----------------------------------------------------------------------------------

    def add_topic(self, name: str, type_name: str, qos_profiles: Iterable[Any] | None = None, *,
                  definition: str | None = None, rihs01: str | None = None) -> int:
        """Create the channel (and, once per type, the schema) of a topic.

        Parameters
        ----------
        name : str
            Topic name, e.g. ``/drone_0/odom``.
        type_name : str
            ``pkg/msg/Type`` (``pkg/Type`` is accepted and normalised).
        qos_profiles : iterable, optional
            The publishers' offered profiles: mappings or rclpy ``QoSProfile`` / ``TopicEndpointInfo``
            objects (see :func:`drone_density_ros.io.qos.qos_profile_dict`). ``None`` stores one
            default reliable, volatile profile.
        definition : str, optional
            The ``ros2msg`` schema text; by default built from the installed ``.msg`` files.
        rihs01 : str, optional
            The type hash; by default read from the installed ``.json`` type description.

        Returns
        -------
        int
            The MCAP channel id. Adding a topic again with the same type returns its id.

        Raises
        ------
        BagWriteError
            If the writer is closed or failed, or the topic exists with another type.
        MessageDefinitionError
            If the type's definition or hash is not installed and was not given.
        """
        package, folder, short = split_type_name(type_name)
        type_name = f'{package}/{folder}/{short}'
        with self._lock:
            self._check_usable()
            if name in self._topics:
                if self._topics[name].type != type_name:
                    raise BagWriteError(self.path, f'topic {name!r} already has type {self._topics[name].type!r}, '
                                                   f'not {type_name!r}')
                return self._channel_ids[name]
            text = schema_text(type_name) if definition is None else definition
            digest = type_hash(type_name) if rihs01 is None else rihs01
            if isinstance(qos_profiles, str):
                raise ValueError('qos_profiles must be profiles (mappings or QoSProfile objects), not a string')
            profiles = _qos_profiles(qos_profiles)
            try:
                if type_name not in self._schema_ids:
                    self._schema_ids[type_name] = self._mcap.register_schema(type_name, 'ros2msg', text.encode('utf-8'))
                channel = self._mcap.register_channel(
                    name, 'cdr', self._schema_ids[type_name],
                    {'offered_qos_profiles': serialize_qos_profiles(profiles), 'topic_type_hash': digest})
            except OSError as err:  # pragma: no cover - registration only buffers in memory
                raise self._fail(err) from err
            self._topics[name] = TopicRecord(name, type_name, profiles, digest)
            self._channel_ids[name] = channel
            self._topic_of_channel[channel] = name
            self._counts[name] = 0
            self._durable_counts[name] = 0
            self._guarded(self._write_metadata, durable=True)
            return channel

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> type name of every topic added so far."""
        return {name: t.type for name, t in self._topics.items()}

    # -- writing ---------------------------------------------------------------------------------

    def write(self, topic: str | int, data: bytes | bytearray | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message.

        Parameters
        ----------
        topic : str or int
            Topic name (or the channel id :meth:`add_topic` returned).
        data : bytes-like
            The message exactly as serialized / received.
        log_time_ns : int
            Receive time [ns] (ROS time, i.e. sim time when ``use_sim_time`` is on).
        publish_time_ns : int, optional
            Publish time [ns]; defaults to ``log_time_ns``.
        sequence : int
            MCAP sequence number (rosbag2 on Jazzy writes 0).

        Raises
        ------
        BagWriteError
            If the topic is unknown, the writer is closed or failed, or the disk write fails
            (the messages of chunks flushed before stay readable).
        ValueError
            If a time is negative or not an integer.
        """
        log_time = self._time(log_time_ns, 'log_time_ns')
        publish_time = log_time if publish_time_ns is None else self._time(publish_time_ns, 'publish_time_ns')
        with self._lock:
            self._check_usable()
            name = self._topic_of_channel.get(topic) if isinstance(topic, int) else topic
            if name not in self._channel_ids:
                raise BagWriteError(self.path, f'unknown topic {topic!r}; call add_topic() first '
                                               f'(known: {sorted(self._channel_ids)})')
            payload = bytes(data)
            self._mcap.add_message(self._channel_ids[name], log_time, payload, publish_time, int(sequence))
            self._counts[name] += 1
            self._span = (log_time, log_time) if self._span is None else (min(self._span[0], log_time),
                                                                          max(self._span[1], log_time))
            now = self._clock()
            if self._chunk_opened_at is None:
                self._chunk_opened_at = now
            self._chunk_bytes += len(payload) + _MESSAGE_OVERHEAD
            if self._chunk_bytes >= self.chunk_size or now - self._chunk_opened_at >= self.max_chunk_age_s:
                self._flush_chunk()

    @staticmethod
    def _time(value: int, what: str) -> int:
        """A time stamp checked to be a non-negative integer of nanoseconds."""
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**64:
            raise ValueError(f'{what} must be an integer number of nanoseconds in [0, 2^64), got {value!r}')
        return value

    def flush_if_due(self) -> bool:
        """Flush the open chunk if its oldest message is older than ``max_chunk_age_s``.

        Returns
        -------
        bool
            Whether a chunk was flushed.

        Raises
        ------
        BagWriteError
            If the disk write fails.
        """
        with self._lock:
            if self.closed or self.error is not None or self._chunk_opened_at is None:
                return False
            if self._clock() - self._chunk_opened_at < self.max_chunk_age_s:
                return False
            self._flush_chunk()
            return True

    def flush(self) -> None:
        """Close the open chunk now and hand it to the operating system.

        Raises
        ------
        BagWriteError
            If the writer is closed or failed, or the disk write fails.
        """
        with self._lock:
            self._check_usable()
            if self._chunk_opened_at is not None:
                self._flush_chunk()

    def _flush_chunk(self) -> None:
        """Finalize the chunk, flush (and optionally fsync) the file, record what is durable."""
        try:
            self._mcap.flush()
            if self.fsync:
                os.fsync(self._stream.fileno())
        except OSError as err:
            raise self._fail(err) from err
        self._chunk_bytes = 0
        self._chunk_opened_at = None
        self._durable_counts = dict(self._counts)
        self._durable_span = self._span
        if self._clock() - self._last_metadata_write >= self.metadata_interval_s:
            self._guarded(self._write_metadata, durable=True)

    # -- metadata --------------------------------------------------------------------------------

    def _metadata(self, durable: bool) -> dict[str, Any]:
        """The BagMetadata mapping for all messages written, or for the flushed ones."""
        counts, span = (self._durable_counts, self._durable_span) if durable else (self._counts, self._span)
        topics = [TopicRecord(t.name, t.type, t.offered_qos_profiles, t.type_description_hash,
                              t.serialization_format, counts[t.name]) for t in self._topics.values()]
        start, end = span if span else (None, None)
        return bag_metadata(self.file_name, topics, start, end, self.custom_data, self.ros_distro)

    def _write_metadata(self, durable: bool) -> None:
        """Rewrite metadata.yaml (raises OSError)."""
        write_metadata_file(self.folder, self._metadata(durable))
        self._last_metadata_write = self._clock()

    def _guarded(self, func: Callable[..., Any], **kwargs: Any) -> Any:
        """Call ``func`` and turn an ``OSError`` into a failed writer and a BagWriteError."""
        try:
            return func(**kwargs)
        except OSError as err:
            raise self._fail(err) from err

    # -- state -----------------------------------------------------------------------------------

    def _fail(self, err: OSError) -> BagWriteError:
        """Remember a disk failure: the writer refuses further writes; flushed chunks are kept."""
        self.error = BagWriteError(self.path, f'{describe_os_error(err)}; {self.durable_message_count} messages '
                                              'flushed before the failure stay readable (check_bag / recover_bag)')
        return self.error

    def _check_usable(self) -> None:
        """Raise if the writer is closed or has failed."""
        if self.error is not None:
            raise BagWriteError(self.path, f'the writer failed earlier and accepts no more data ({self.error.reason})')
        if self.closed:
            raise BagWriteError(self.path, 'the writer is closed')

    @property
    def message_count(self) -> int:
        """Messages accepted by :meth:`write` so far."""
        return sum(self._counts.values())

    @property
    def durable_message_count(self) -> int:
        """Messages in chunks already handed to the operating system (they survive a killed process)."""
        return sum(self._durable_counts.values())

    def message_counts(self) -> dict[str, int]:
        """Messages accepted per topic.

        Returns
        -------
        dict of str to int
            Topic name -> number of messages written.
        """
        return dict(self._counts)

    # -- closing ---------------------------------------------------------------------------------

    def close(self) -> None:
        """Flush, write the ``rosbag2`` metadata record and the summary, close, rewrite metadata.yaml.

        Closing a writer that failed earlier releases the file, rewrites ``metadata.yaml`` for the
        flushed messages if it can, and does not raise again. Closing twice does nothing.

        Raises
        ------
        BagWriteError
            If finishing the file or writing ``metadata.yaml`` fails.
        """
        with self._lock:
            if self.closed:
                return
            self.closed = True
            if self.error is not None:
                self._abandon()
                try:
                    self._write_metadata(durable=True)
                except OSError:
                    pass
                return
            try:
                self._mcap.flush()
                self._durable_counts, self._durable_span = dict(self._counts), self._span
                self._mcap.add_metadata('rosbag2', {'serialized_metadata': dump(self._metadata(durable=False)),
                                                    'ROS_DISTRO': self.ros_distro})
                self._mcap.finish()
                self._stream.flush()
                os.fsync(self._stream.fileno())
                self._stream.close()
                self._write_metadata(durable=False)
            except OSError as err:
                self._fail(err)
                self._abandon()
                raise self.error from err

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def __repr__(self) -> str:
        state = 'failed' if self.error else 'closed' if self.closed else 'open'
        return f'BagWriter({str(self.folder)!r}, {state}, {len(self._topics)} topics, {self.message_count} messages)'
