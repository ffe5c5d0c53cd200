"""An MCAP file written in chunks of many messages at once (numpy and pyarrow, no Python loop
per message).

The file's structure (header, schemas, channels, metadata, chunk and message indexes,
statistics, summary offsets, footer) is serialised by the ``mcap`` library's record classes, as
its own ``Writer`` does; only the chunks' message records are built here, vectorised: the
library's per-message ``Writer.add_message`` costs about 5 us a message, which made MCAP the
slowest writer (two messages per servo tick).
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import IO

import numpy as np

MESSAGE_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                           ("log_time", "<u8"), ("publish_time", "<u8")])  # 31 bytes, packed
CHUNK_BYTES = 1 << 20  # uncompressed chunk size aimed at, as the library's default
ZSTD_LEVEL = 1  # 2.4x faster than the default 3 on fircnc's messages, files about as small


class McapFile:
    """Writes one MCAP file to a binary stream: :meth:`start`, schemas and channels, metadata,
    then :meth:`add_ticks` (messages of several channels per tick) as often as needed, and
    :meth:`finish`. Chunks are zstd-compressed, indexed by channel and time."""

    def __init__(self, stream: IO[bytes], library: str) -> None:
        from mcap.data_stream import RecordBuilder

        self.stream, self.library = stream, library
        self.records = RecordBuilder()
        self.schemas: list = []
        self.channels: list = []
        self.metadata_indexes: list = []
        self.chunk_indexes: list = []
        self.channel_counts: dict[int, int] = defaultdict(int)
        self.message_count, self.start_time, self.end_time = 0, 0, 0

    def _flush(self) -> None:
        self.stream.write(self.records.end())

    def start(self) -> None:
        from mcap.records import Header
        from mcap.writer import MCAP0_MAGIC

        self.stream.write(MCAP0_MAGIC)
        Header(profile="", library=self.library).write(self.records)
        self._flush()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema in the data section (and the summary); its id."""
        from mcap.records import Schema

        schema = Schema(id=len(self.schemas) + 1, name=name, encoding=encoding, data=data)
        self.schemas.append(schema)
        schema.write(self.records)
        self._flush()
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        """A channel in the data section (and the summary); its id."""
        from mcap.records import Channel

        channel = Channel(id=len(self.channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata={})
        self.channels.append(channel)
        channel.write(self.records)
        self._flush()
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        from mcap.records import Metadata, MetadataIndex

        offset = self.stream.tell()
        Metadata(name=name, metadata=data).write(self.records)
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=self.records.count, name=name))
        self._flush()

    def add_ticks(self, log_time: np.ndarray, messages: list[tuple[int, list]]) -> None:
        """Messages at the times ``log_time`` (N, int ns; also their publish time), one per tick
        on each channel of ``messages`` ((channel id, the pieces of its N message texts: literal
        strings, the same in every message, and pyarrow string arrays of N, joined tick by
        tick)), in that order within a tick; cut into chunks of about ``CHUNK_BYTES``. Each
        record is one more piece (its header) of a single join over all channels."""
        import pyarrow as pa
        import pyarrow.compute as pc

        ticks = len(log_time)
        if ticks == 0:
            return
        log_time = np.asarray(log_time, dtype=np.int64)
        pieces, record_lengths = [], []
        for channel, parts in messages:
            lengths = np.zeros(ticks, dtype=np.int64)
            for part in parts:
                lengths += len(part.encode()) if isinstance(part, str) else \
                    pc.binary_length(part).to_numpy(zero_copy_only=False)
            header = np.zeros(ticks, MESSAGE_HEADER)
            header["opcode"] = 0x05
            header["length"] = MESSAGE_HEADER.itemsize - 9 + lengths
            header["channel"], header["log_time"], header["publish_time"] = channel, log_time, log_time
            pieces.append(pa.FixedSizeBinaryArray.from_buffers(pa.binary(MESSAGE_HEADER.itemsize), ticks,
                                                               [None, pa.py_buffer(header.tobytes())]
                                                               ).cast(pa.large_binary()))
            pieces += [pa.scalar(part.encode(), pa.large_binary()) if isinstance(part, str) else
                       part.cast(pa.large_binary()) for part in parts]
            record_lengths.append(MESSAGE_HEADER.itemsize + lengths)
        rows = pc.binary_join_element_wise(*pieces, pa.scalar(b"", pa.large_binary()))
        row_length = np.sum(record_lengths, axis=0)
        row_end = np.cumsum(row_length)
        values = memoryview(rows.buffers()[2])
        base = int(np.frombuffer(rows.buffers()[1], dtype=np.int64)[rows.offset])  # large: 64-bit offsets
        first = 0
        while first < ticks:
            # ticks up to about CHUNK_BYTES past the chunk's start (at least one)
            done = row_end[first - 1] if first else 0
            stop = max(int(np.searchsorted(row_end, done + CHUNK_BYTES, side="right")), first + 1)
            chunk = values[base + done:base + int(row_end[stop - 1])]
            # each channel's message offsets within the chunk
            row_start = np.concatenate([[0], np.cumsum(row_length[first:stop - 1])])
            within, offsets = 0, {}
            for (channel, _), lengths in zip(messages, record_lengths):
                offsets[channel] = row_start + within
                within = within + lengths[first:stop]
            self._write_chunk(chunk, log_time[first:stop], offsets)
            first = stop
        for channel, _ in messages:
            self.channel_counts[channel] += ticks
        self.start_time = int(log_time.min()) if self.message_count == 0 else min(self.start_time, int(log_time.min()))
        self.end_time = max(self.end_time, int(log_time.max()))
        self.message_count += ticks * len(messages)

    def _write_chunk(self, data: memoryview, log_time: np.ndarray, offsets: dict[int, np.ndarray]) -> None:
        """One zstd chunk of the message records ``data``, then its message indexes (each
        channel's (log time, offset in the chunk) pairs), indexed in the summary."""
        import zstandard
        from mcap.records import Chunk, ChunkIndex

        compressed = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(data)
        start, end = int(log_time.min()), int(log_time.max())
        chunk_offset = self.stream.tell()
        Chunk(compression="zstd", data=compressed, message_start_time=start, message_end_time=end,
              uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data)).write(self.records)
        chunk_length = self.records.count
        self._flush()
        index_offset = self.stream.tell()
        index_offsets, indexes = {}, []
        for channel, offset in offsets.items():
            pairs = np.column_stack([log_time, offset]).astype("<u8").tobytes()
            index_offsets[channel] = index_offset + sum(len(b) for b in indexes)
            indexes.append(struct.pack("<BQHI", 0x07, 2 + 4 + len(pairs), channel, len(pairs)) + pairs)
        index = b"".join(indexes)
        self.stream.write(index)
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=index_offsets, message_index_length=len(index),
            compression="zstd", compressed_size=len(compressed), uncompressed_size=len(data)))

    def finish(self) -> None:
        """Data end, the summary (schemas, channels, statistics, chunk and metadata indexes),
        its offsets, the footer and the closing magic, as the library's ``Writer.finish``."""
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset
        from mcap.writer import MCAP0_MAGIC

        DataEnd(data_section_crc=0).write(self.records)
        self._flush()
        summary_start = self.stream.tell()
        summary = RecordBuilder()
        statistics = Statistics(
            message_count=self.message_count, schema_count=len(self.schemas), channel_count=len(self.channels),
            attachment_count=0, metadata_count=len(self.metadata_indexes), chunk_count=len(self.chunk_indexes),
            message_start_time=self.start_time, message_end_time=self.end_time,
            channel_message_counts=dict(self.channel_counts))
        groups = [(Opcode.SCHEMA, self.schemas), (Opcode.CHANNEL, self.channels), (Opcode.STATISTICS, [statistics]),
                  (Opcode.CHUNK_INDEX, self.chunk_indexes), (Opcode.METADATA_INDEX, self.metadata_indexes)]
        offsets = []
        for opcode, records in groups:
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                         group_length=summary.count - group_start))
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start),
                         zlib.crc32(data))
        self.stream.write(data)
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(self.records)
        self._flush()
        self.stream.write(MCAP0_MAGIC)
