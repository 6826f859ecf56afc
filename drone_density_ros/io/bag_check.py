"""Check a bag for completeness and readability; rewrite a cut bag as a complete one."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.yaml_safe import BAG_METADATA_LIMITS, parse_yaml
from .bag_files import bag_files, metadata_or_none, read_metadata_yaml
from .bag_writer import DEFAULT_CHUNK_SIZE, BagWriter
from .decoding import decoder_cache
from .errors import BagReadError
from .mcap_scan import McapScanner
from .qos import qos_profile_dict

__all__ = ['CheckReport', 'check_bag', 'recover_bag']


@dataclass
class CheckReport:
    """What :func:`check_bag` found.

    Attributes
    ----------
    path : str
        The bag folder or file checked.
    files : list of str
        The MCAP files read.
    complete : bool
        Every file ends with summary, footer and magic, and every count agrees (no problem found).
    truncated : bool
        Some file is cut short: its summary and footer are missing (killed writer, full disk).
    has_summary : bool
        Every file's summary section (statistics, indexes) was reached.
    messages : dict of str to int
        Readable messages per topic (in whole, CRC-valid chunks; decodable when ``decode``).
    types : dict of str to str
        Type of every topic found.
    undecodable : dict of str to int
        Messages per topic that were whole but could not be decoded.
    expected : dict of str to int
        Counts the file's statistics (complete files) or ``metadata.yaml`` claim.
    chunks, corrupt_chunks, message_indexes : int
        Whole chunks read, chunks skipped as unreadable, message-index records seen.
    compressions : list of str
        Chunk compressions seen.
    profile, library : str
        From the MCAP header.
    readable_bytes, size : int
        Bytes of whole records and the total, summed over the files.
    problems : list of str
        Everything found wrong, in words.
    """

    path: str
    files: list[str] = field(default_factory=list)
    complete: bool = True
    truncated: bool = False
    has_summary: bool = True
    messages: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    undecodable: dict[str, int] = field(default_factory=dict)
    expected: dict[str, int] = field(default_factory=dict)
    chunks: int = 0
    corrupt_chunks: int = 0
    message_indexes: int = 0
    compressions: list[str] = field(default_factory=list)
    profile: str = ''
    library: str = ''
    readable_bytes: int = 0
    size: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        """Readable messages over all topics."""
        return sum(self.messages.values())

    def __str__(self) -> str:
        state = 'complete' if self.complete else 'TRUNCATED' if self.truncated else 'DAMAGED'
        lines = [f'{self.path}: {state}, {self.message_count} readable messages in {self.chunks} chunks '
                 f'({self.readable_bytes} of {self.size} bytes), profile {self.profile!r}']
        for topic in sorted(self.types):
            extra = f', {self.undecodable[topic]} undecodable' if self.undecodable.get(topic) else ''
            claimed = f' (claimed {self.expected[topic]})' if topic in self.expected else ''
            lines.append(f'  {topic} [{self.types[topic]}]: {self.messages.get(topic, 0)}{claimed}{extra}')
        lines += [f'  problem: {p}' for p in self.problems]
        return '\n'.join(lines)


def check_bag(path: str | os.PathLike, *, decode: bool = True) -> CheckReport:
    """Read a bag record by record and report whether it is complete and what is readable.

    Parameters
    ----------
    path : str or os.PathLike
        A bag folder or an ``.mcap`` file.
    decode : bool
        Also decode every message with its stored schema (counts only decodable ones as readable).

    Returns
    -------
    CheckReport
        Never raises for a damaged file: truncation, corrupt chunks and count mismatches are
        reported in it.

    Raises
    ------
    BagReadError
        If the path does not exist, holds no MCAP file, or a file is not MCAP at all.
    """
    report = CheckReport(path=os.fspath(path))
    files = bag_files(path)
    decoder = decoder_cache() if decode else None
    for f in files:
        _check_file(f, report, decoder, len(files) > 1)
    meta = _folder_metadata(Path(path), report)
    if meta is not None and report.has_summary and not report.truncated:
        _compare_metadata(meta, report)
    report.complete = report.complete and not report.problems
    return report


def _check_file(f: Path, report: CheckReport, decoder, prefix: bool) -> None:
    """Scan one file into the report."""
    scanner = McapScanner(f)
    st = scanner.state
    tag = f'{f.name}: ' if prefix else ''
    counts: dict[int, int] = {}
    bad = 0
    for schema, channel, message in scanner.messages():
        report.types[channel.topic] = schema.name if schema else ''
        if decoder is not None:
            try:
                decoder(schema, channel, message)
            except Exception:  # any failure means the message cannot be used
                report.undecodable[channel.topic] = report.undecodable.get(channel.topic, 0) + 1
                bad += 1
                continue
        counts[channel.id] = counts.get(channel.id, 0) + 1
        report.messages[channel.topic] = report.messages.get(channel.topic, 0) + 1
    for channel in st.channels.values():
        schema = st.schemas.get(channel.schema_id)
        report.types.setdefault(channel.topic, schema.name if schema else '')
        report.messages.setdefault(channel.topic, 0)
    report.files.append(str(f))
    report.chunks += st.chunks
    report.corrupt_chunks += st.corrupt_chunks
    report.message_indexes += st.message_indexes
    report.compressions = sorted(set(report.compressions) | st.chunk_compressions)
    report.readable_bytes += st.readable_bytes
    report.size += st.size
    if st.header is not None:
        report.profile, report.library = st.header.profile, st.header.library
    report.problems += [tag + p for p in st.problems]
    report.truncated = report.truncated or not st.footer
    report.has_summary = report.has_summary and st.statistics is not None
    report.complete = report.complete and st.complete and st.statistics is not None
    if st.statistics is not None:
        for cid, n in st.statistics.channel_message_counts.items():
            channel = st.channels.get(cid)
            if channel is not None:
                report.expected[channel.topic] = report.expected.get(channel.topic, 0) + n
        if st.statistics.message_count != sum(counts.values()) + bad:
            report.problems.append(f'{tag}statistics claim {st.statistics.message_count} messages, '
                                   f'{sum(counts.values())} are readable')
    elif st.footer:
        report.problems.append(f'{tag}the file has a footer but no statistics record')


def _folder_metadata(path: Path, report: CheckReport) -> dict[str, Any] | None:
    """The folder's metadata.yaml mapping (problems go to the report)."""
    if not path.is_dir():
        return None
    try:
        meta = read_metadata_yaml(path)
    except BagReadError as err:
        report.problems.append(err.reason)
        return None
    if meta is None:
        report.problems.append('the folder has no metadata.yaml')
    return meta


def _compare_metadata(meta: dict[str, Any], report: CheckReport) -> None:
    """Check that metadata.yaml's counts are the file's."""
    try:
        claimed = {t['topic_metadata']['name']: int(t['message_count']) for t in meta.get('topics_with_message_count') or []}
        total = int(meta.get('message_count', -1))
    except (KeyError, TypeError, ValueError) as err:
        report.problems.append(f'metadata.yaml topics are malformed ({err})')
        return
    for topic, n in sorted(claimed.items()):
        if report.messages.get(topic, 0) != n:
            report.problems.append(f'metadata.yaml claims {n} messages on {topic}, the file has {report.messages.get(topic, 0)}')
    if total != report.message_count:
        report.problems.append(f'metadata.yaml claims {total} messages in all, the file has {report.message_count}')


def _qos_of(channel) -> list[dict[str, Any]]:
    """The offered QoS profiles stored in a channel's metadata (empty if absent or unreadable)."""
    text = channel.metadata.get('offered_qos_profiles', '')
    try:
        items = parse_yaml(text, 'offered_qos_profiles', BAG_METADATA_LIMITS) if text else []
        return [qos_profile_dict(p) for p in items or []]
    except (ValueError, TypeError, KeyError):          # (ConfigError is a ValueError)
        return []


def recover_bag(path: str | os.PathLike, out_path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE) -> CheckReport:
    """Rewrite every readable message of a (cut) bag into a new, complete bag folder.

    Schemas, type hashes, QoS profiles, times and the message bytes are copied unchanged; topics
    whose messages were all lost are kept (with zero messages). ``custom_data`` and ``ros_distro``
    are taken from the old ``metadata.yaml`` when there is one.

    Parameters
    ----------
    path : str or os.PathLike
        The damaged bag folder or ``.mcap`` file.
    out_path : str or os.PathLike
        The new bag folder (must not exist or be empty).
    chunk_size : int
        Chunk size of the new file.

    Returns
    -------
    CheckReport
        :func:`check_bag` of the new bag.

    Raises
    ------
    BagReadError
        If the input cannot be read at all, or a topic has no ``ros2msg`` schema.
    BagWriteError
        If the output cannot be written.
    """
    files = bag_files(path)
    meta = metadata_or_none(path)
    custom = (meta or {}).get('custom_data') or None
    distro = (meta or {}).get('ros_distro') or 'jazzy'
    with BagWriter(out_path, chunk_size=chunk_size, custom_data=custom, ros_distro=str(distro)) as out:
        for f in files:
            scanner = McapScanner(f)
            for schema, channel, message in scanner.messages():
                _add_topic(out, f, schema, channel)
                out.write(channel.topic, message.data, message.log_time, message.publish_time, message.sequence)
            for channel in scanner.state.channels.values():
                _add_topic(out, f, scanner.state.schemas.get(channel.schema_id), channel)
    return check_bag(out_path)


def _add_topic(out: BagWriter, f: Path, schema, channel) -> None:
    """Create a channel of the old file in the new bag (once)."""
    if channel.topic in out.topics:
        return
    if schema is None or schema.encoding != 'ros2msg':
        raise BagReadError(f, f'topic {channel.topic!r} has no ros2msg schema; it cannot be rewritten as a rosbag2 bag')
    out.add_topic(channel.topic, schema.name, _qos_of(channel), definition=schema.data.decode('utf-8'),
                  rihs01=channel.metadata.get('topic_type_hash', ''))
