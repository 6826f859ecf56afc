"""A forgiving, sequential MCAP scanner: every record up to the first one the file does not hold whole.

The ``mcap`` reader either needs the summary at the end of the file (seeking reader) or parses
records blindly (stream reader: a record cut by the end of the file is read short, not rejected).
A bag whose writer was killed, or whose disk filled up, ends in the middle of a chunk and has no
summary or footer. This scanner checks every record's length against the file size before parsing
it, validates chunk CRCs, skips a chunk it cannot decompress, and stops cleanly at the cut, so the
messages of every complete chunk can be read.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk

from .errors import BagReadError, describe_os_error

__all__ = ['MAGIC', 'ScanState', 'McapScanner']

MAGIC = b'\x89MCAP0\r\n'

_READERS = {
    Opcode.HEADER: Header.read, Opcode.FOOTER: Footer.read, Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read,
    Opcode.CHUNK: Chunk.read, Opcode.MESSAGE_INDEX: MessageIndex.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.STATISTICS: Statistics.read, Opcode.METADATA: Metadata.read, Opcode.METADATA_INDEX: MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: SummaryOffset.read, Opcode.DATA_END: DataEnd.read,
}


def _opcode_name(opcode: int) -> str:
    """The record kind of an opcode, for messages."""
    try:
        return Opcode(opcode).name
    except ValueError:
        return f'opcode 0x{opcode:02x}'


@dataclass
class ScanState:
    """What a scan found; filled in while :meth:`McapScanner.messages` runs.

    Attributes
    ----------
    size : int
        File size [bytes].
    header : mcap.records.Header or None
        The header record.
    schemas, channels : dict
        By id, from the data section (and the summary, if reached).
    statistics : mcap.records.Statistics or None
        The summary's statistics record (complete files only).
    metadata : list of mcap.records.Metadata
        Metadata records (e.g. ``rosbag2``).
    chunks, corrupt_chunks, message_indexes, chunk_indexes, metadata_indexes : int
        Record counts.
    chunk_compressions : set of str
        Compression of the chunks seen (``'zstd'``, ``''``, ...).
    data_end, footer, end_magic : bool
        Whether the data-end record, the footer and the closing magic were reached.
    readable_bytes : int
        Offset up to which the file consists of whole records.
    problems : list of str
        Everything that is not as a complete MCAP file should be.
    """

    size: int = 0
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    metadata: list[Metadata] = field(default_factory=list)
    chunks: int = 0
    corrupt_chunks: int = 0
    message_indexes: int = 0
    chunk_indexes: int = 0
    metadata_indexes: int = 0
    chunk_compressions: set[str] = field(default_factory=set)
    data_end: bool = False
    footer: bool = False
    end_magic: bool = False
    readable_bytes: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Whether the file ends with its footer and magic (it was closed properly)."""
        return self.footer and self.end_magic


class McapScanner:
    """Sequential reader of a possibly truncated MCAP file.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file.

    Raises
    ------
    BagReadError
        If the file does not exist, cannot be opened, or does not start with the MCAP magic.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.state = ScanState()
        try:
            self.state.size = self.path.stat().st_size
            with open(self.path, 'rb') as f:
                magic = f.read(len(MAGIC))
        except OSError as err:
            raise BagReadError(self.path, describe_os_error(err)) from None
        if magic != MAGIC:
            what = 'the file is empty' if not magic else f'it does not start with the MCAP magic (starts with {magic[:8]!r})'
            raise BagReadError(self.path, f'not an MCAP file: {what}')

    def messages(self) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Messages of every whole record and chunk, in file order; :attr:`state` is filled meanwhile.

        Yields
        ------
        tuple
            ``(schema, channel, message)``; schema is ``None`` for a schemaless channel.
        """
        st = self.state
        with open(self.path, 'rb') as f:
            pos = len(MAGIC)
            while True:
                st.readable_bytes = pos
                if pos + 9 > st.size:
                    cut = 'the file ends' if pos == st.size else f'a record header is cut at offset {pos}'
                    st.problems.append(f'{cut} before the footer: the file is truncated '
                                       '(writer killed or disk full); the summary and indexes are missing')
                    return
                f.seek(pos)
                opcode, length = struct.unpack('<BQ', f.read(9))
                end = pos + 9 + length
                if end > st.size:
                    st.problems.append(f'{_opcode_name(opcode)} record at offset {pos} is cut: it needs {length} bytes, '
                                       f'{st.size - pos - 9} are present (file truncated, summary and footer missing)')
                    return
                body = f.read(length)
                try:
                    record = self._parse(opcode, body)
                except Exception as err:  # any parse failure means corrupt bytes
                    st.problems.append(f'{_opcode_name(opcode)} record at offset {pos} is corrupt ({err}); reading stopped')
                    return
                pos = end
                if isinstance(record, Footer):
                    st.footer, st.readable_bytes = True, pos
                    f.seek(pos)
                    st.end_magic = f.read(len(MAGIC)) == MAGIC
                    st.readable_bytes = pos + len(MAGIC) if st.end_magic else pos
                    if not st.end_magic:
                        st.problems.append('the footer is not followed by the closing MCAP magic')
                    return
                yield from self._dispatch(record, pos - 9 - length)

    @staticmethod
    def _parse(opcode: int, body: bytes):
        """One record from its body bytes (``None`` for an unknown opcode, which MCAP allows)."""
        reader = _READERS.get(opcode)
        if reader is None:
            return None
        stream = ReadDataStream(io.BytesIO(body))
        return Message.read(stream, len(body)) if opcode == Opcode.MESSAGE else reader(stream)

    def _dispatch(self, record, offset: int) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Update the state for one top-level record; yield its messages."""
        st = self.state
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception as err:  # bad compression or CRC: skip the chunk, keep going
                st.corrupt_chunks += 1
                st.problems.append(f'chunk at offset {offset} cannot be read ({err}); skipped')
                return
            st.chunks += 1
            st.chunk_compressions.add(record.compression)
            for rec in inner:
                yield from self._dispatch(rec, offset)
        elif isinstance(record, Header):
            st.header = record
        elif isinstance(record, Schema):
            st.schemas[record.id] = record
        elif isinstance(record, Channel):
            st.channels[record.id] = record
        elif isinstance(record, Message):
            channel = st.channels.get(record.channel_id)
            if channel is None:
                st.problems.append(f'message at offset {offset} refers to unknown channel {record.channel_id}; skipped')
                return
            yield st.schemas.get(channel.schema_id), channel, record
        elif isinstance(record, Metadata):
            st.metadata.append(record)
        elif isinstance(record, Statistics):
            st.statistics = record
        elif isinstance(record, MessageIndex):
            st.message_indexes += 1
        elif isinstance(record, ChunkIndex):
            st.chunk_indexes += 1
        elif isinstance(record, MetadataIndex):
            st.metadata_indexes += 1
        elif isinstance(record, DataEnd):
            st.data_end = True
