"""Writing an MCAP file: an indexed, chunked file whose messages are in log-time order.

All channels' messages are merged in log-time order, cut into chunks of about ``chunk_bytes``,
each followed by one Message Index per channel; the summary holds the schemas, channels,
statistics, chunk and metadata indexes and summary offsets; every CRC is written. The chunks and
message indexes are built here as whole numpy arrays (where the time goes); every other record
is serialized by the official ``mcap`` record classes. (``mcap.writer.Writer`` takes messages
one at a time and builds its own chunks: it has no way in for chunks made elsewhere.)
"""

from __future__ import annotations

import struct
from typing import BinaryIO

import numpy as np
from mcap import records as mr

from gins.io.mcap_format import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    _serialize,
    crc32,
)


class McapWriter:
    """Write an indexed, chunked MCAP file whose messages are in log-time order.

    Parameters
    ----------
    stream : binary file opened for writing
    profile : MCAP profile (``ros2``)
    library : the writing library, recorded in the header
    compression : ``zstd``, ``lz4`` or ``""``
    chunk_bytes : target uncompressed chunk size [bytes]
    level : zstd level (1 is fast; 19 makes the smallest files, ~100x slower)

    Messages given by ``add_messages`` are held until ``finish``, which merges the
    channels by log time (a channel's own order is kept, ``merge_order``), writes the chunks with
    their message indexes, the data end and the summary. A long log is written as it comes
    instead: its records stamped by ``stamp`` a piece at a time and given, already merged, to
    ``add_ordered``, which writes each chunk once complete (``gins.io.convert``); the file is the
    same either way.
    """

    def __init__(self, stream: BinaryIO, profile: str = "ros2", library: str = "gins",
                 compression: str = "zstd", chunk_bytes: int = 1 << 20, level: int = 1):
        if compression not in ("zstd", "lz4", ""):
            raise ValueError(f"unknown compression {compression!r}")
        self.f = stream
        self.compression = compression
        self.chunk_bytes = chunk_bytes
        self.schemas: dict[int, mr.Schema] = {}
        self.channels: dict[int, mr.Channel] = {}
        self.messages: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # channel -> (uint8 (n, L), log_time)
        self.chunk_index: list[mr.ChunkIndex] = []
        self.metadata_index: list[mr.MetadataIndex] = []
        self.counts: dict[int, int] = {}            # channel -> messages given (``stamp``)
        self.span: tuple[int, int] | None = None    # first and last log time given [ns]
        self._data_pos = 0                          # bytes of message records given to ``add_ordered``
        self._pending: list[tuple[bytes, np.ndarray, np.ndarray, np.ndarray]] = []   # the chunk being filled
        self._pending_chunk = -1
        self.pos = 0
        self.crc = 0
        if compression == "zstd":
            import zstandard

            self._compress = zstandard.ZstdCompressor(level=level).compress
        elif compression == "lz4":
            import lz4.frame

            self._compress = lz4.frame.compress
        else:
            self._compress = bytes
        self._write(MAGIC + _serialize(mr.Header(profile=profile, library=library)))

    def _write(self, b) -> None:
        self.f.write(b)
        self.pos += len(b)
        self.crc = crc32(b, self.crc)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self.schemas) + 1
        self.schemas[sid] = mr.Schema(id=sid, name=name, encoding=encoding, data=data)
        self._write(_serialize(self.schemas[sid]))
        return sid

    def add_channel(self, topic: str, schema_id: int, message_encoding: str = "cdr",
                    metadata: dict[str, str] | None = None) -> int:
        cid = len(self.channels) + 1
        self.channels[cid] = mr.Channel(id=cid, topic=topic, message_encoding=message_encoding,
                                        metadata=dict(metadata or {}), schema_id=schema_id)
        self._write(_serialize(self.channels[cid]))
        self.counts[cid] = 0
        return cid

    def add_messages(self, channel_id: int, records: np.ndarray, log_time: np.ndarray) -> None:
        """Queue the messages of one channel (once per channel), merged with the others by ``finish``.

        Parameters
        ----------
        records : structured array whose first 31 bytes are ``MESSAGE_HEADER``
            (filled here) and the rest the encoded payload
        log_time : int64 ns, one per record
        """
        if channel_id in self.messages:
            raise ValueError(f"messages of channel {channel_id} given twice")
        raw = self.stamp(channel_id, records, log_time)
        self.messages[channel_id] = (raw, np.asarray(log_time, dtype=np.int64))

    def stamp(self, channel_id: int, records: np.ndarray, log_time: np.ndarray) -> np.ndarray:
        """Fill the record headers of a channel's next messages (their sequence numbers go on from
        the messages it was given before) and count them; the records as (n, L) bytes.

        Parameters
        ----------
        records : structured array whose first 31 bytes are ``MESSAGE_HEADER`` and the rest the
            encoded payload (may be empty: the channel is then counted with no messages)
        log_time : int64 ns, one per record
        """
        n = len(records)
        log_time = np.asarray(log_time, dtype=np.int64)
        if n and log_time.min() < 0:
            raise ValueError("log times before 1970 do not fit MCAP's unsigned timestamps")
        first = self.counts.get(channel_id, 0)
        records["_op"] = OP_MESSAGE
        records["_len"] = records.dtype.itemsize - 9
        records["_channel"] = channel_id
        records["_sequence"] = np.arange(first, first + n, dtype=np.int64) % (1 << 32)
        records["_log_time"] = log_time
        records["_publish_time"] = log_time
        self.counts[channel_id] = first + n
        if n:
            lo, hi = int(log_time.min()), int(log_time.max())
            self.span = (lo, hi) if self.span is None else (min(self.span[0], lo), max(self.span[1], hi))
        return np.ascontiguousarray(records).view(np.uint8).reshape(n, records.dtype.itemsize)

    def add_ordered(self, data, log_time: np.ndarray, channel: np.ndarray, size: np.ndarray) -> None:
        """Write messages in their final order (log time across channels, see ``finish``), as they
        come: cut into chunks of ``chunk_bytes`` by their offsets in the data (a chunk holds the
        messages that start in its ``chunk_bytes``), each chunk written once complete (the last
        one by ``finish``).

        Parameters
        ----------
        data : the records back to back (bytes-like), headers filled (``stamp``)
        log_time : int64 ns, channel : channel ids, size : record sizes [bytes], one per message
        """
        n = len(log_time)
        if not n:
            return
        size = np.asarray(size, np.int64)
        end = self._data_pos + np.cumsum(size)
        start = end - size
        chunk = start // self.chunk_bytes
        base, self._data_pos = self._data_pos, int(end[-1])
        mv = memoryview(data).cast("B")
        cuts = (np.flatnonzero(chunk[1:] != chunk[:-1]) + 1).tolist()
        for a, b in zip([0, *cuts], [*cuts, n], strict=True):
            c = int(chunk[a])
            if self._pending and c != self._pending_chunk:
                self._flush_chunk()
            self._pending.append((bytes(mv[int(start[a]) - base : int(end[b - 1]) - base]), log_time[a:b],
                                  channel[a:b], start[a:b]))
            self._pending_chunk = c

    def _flush_chunk(self) -> None:
        if not self._pending:
            return
        data = b"".join(p[0] for p in self._pending)
        lt, ch, start = (np.concatenate([p[i] for p in self._pending]) for i in (1, 2, 3))
        self._pending = []
        self._write_chunk(data, lt, start - start[0], ch)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        rec = _serialize(mr.Metadata(name=name, metadata=data))
        self.metadata_index.append(mr.MetadataIndex(offset=self.pos, length=len(rec), name=name))
        self._write(rec)

    def _write_chunks(self) -> None:
        """The queued messages of every channel merged in log-time order (``merge_order``), given
        to ``add_ordered`` a chunk's worth at a time."""
        cids = [c for c, (raw, _) in self.messages.items() if len(raw)]
        if not cids:
            return
        raws = [self.messages[c][0] for c in cids]
        lts = [self.messages[c][1] for c in cids]
        k_o, row_o = merge_order([np.maximum.accumulate(lt) for lt in lts])
        lt_o = np.concatenate(lts)[np.concatenate([[0], np.cumsum([len(r) for r in raws])[:-1]])[k_o] + row_o]
        size_o = np.array([r.shape[1] for r in raws], np.int64)[k_o]
        cid_o = np.array(cids, np.int64)[k_o]
        end_o = np.cumsum(size_o)
        chunk_o = (end_o - size_o) // self.chunk_bytes
        chunk_first = np.flatnonzero(np.concatenate([[True], chunk_o[1:] != chunk_o[:-1]]))
        chunk_last = np.concatenate([chunk_first[1:], [len(k_o)]])
        for a, b in zip(chunk_first.tolist(), chunk_last.tolist(), strict=True):
            self.add_ordered(gather(raws, k_o[a:b], row_o[a:b]), lt_o[a:b], cid_o[a:b], size_o[a:b])

    def _write_chunk(self, data: bytes, lt: np.ndarray, offsets: np.ndarray, ch: np.ndarray) -> None:
        """One chunk: its messages' bytes, log times, offsets in ``data`` and channel ids; then one
        message index per channel, in channel id order."""
        comp = self._compress(data)
        start, end = int(lt.min()), int(lt.max())
        comp_name = self.compression.encode()
        body = (struct.pack("<QQQI", start, end, len(data), crc32(data))
                + struct.pack("<I", len(comp_name)) + comp_name + struct.pack("<Q", len(comp)))
        offset = self.pos
        self._write(struct.pack("<BQ", OP_CHUNK, len(body) + len(comp)) + body)
        self._write(comp)
        length = self.pos - offset
        mi_offsets = {}
        mi_start = self.pos
        for cid in np.unique(ch).tolist():
            sel = ch == cid
            idx = np.empty((int(sel.sum()), 2), dtype="<u8")
            idx[:, 0] = lt[sel]
            idx[:, 1] = offsets[sel]
            raw = idx.tobytes()
            mi_offsets[cid] = self.pos
            self._write(struct.pack("<BQHI", OP_MESSAGE_INDEX, 6 + len(raw), cid, len(raw)) + raw)
        self.chunk_index.append(mr.ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=offset, chunk_length=length,
            message_index_offsets=mi_offsets, message_index_length=self.pos - mi_start,
            compression=self.compression, compressed_size=len(comp), uncompressed_size=len(data)))

    def finish(self) -> None:
        """Write the chunks, the data end, the summary (schemas, channels, statistics, indexes), the footer."""
        self._write_chunks()
        self._flush_chunk()
        self._write(_serialize(mr.DataEnd(data_section_crc=self.crc)))
        summary_start = self.pos
        counts = dict(self.counts)
        stats = mr.Statistics(
            message_count=sum(counts.values()), schema_count=len(self.schemas),
            channel_count=len(self.channels), attachment_count=0, metadata_count=len(self.metadata_index),
            chunk_count=len(self.chunk_index),
            message_start_time=self.span[0] if self.span else 0,
            message_end_time=self.span[1] if self.span else 0,
            channel_message_counts=counts)
        groups = [(OP_SCHEMA, _serialize(*self.schemas.values())),
                  (OP_CHANNEL, _serialize(*self.channels.values())),
                  (OP_STATISTICS, _serialize(stats)),
                  (OP_CHUNK_INDEX, _serialize(*self.chunk_index)),
                  (OP_METADATA_INDEX, _serialize(*self.metadata_index))]
        summary = b""
        offsets = []
        for op, blob in groups:
            if blob:
                offsets.append(mr.SummaryOffset(group_opcode=op, group_start=summary_start + len(summary),
                                                group_length=len(blob)))
                summary += blob
        summary_offset_start = summary_start + len(summary)
        summary += _serialize(*offsets)
        head = _serialize(mr.Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                    summary_crc=0))[:-4]
        crc = crc32(head, crc32(summary))
        self.f.write(summary + head + struct.pack("<I", crc) + MAGIC)


def merge_order(keys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The order in which channels' messages are written: by key (a channel's running maximum of
    its log times, so that its own order is kept even when its stamps are not), ties by channel
    (its place in ``keys``), then by row. Returns (channel index, row) of each message in order."""
    key = np.concatenate(keys)
    k_of = np.concatenate([np.full(len(k), i, np.int64) for i, k in enumerate(keys)])
    row_of = np.concatenate([np.arange(len(k), dtype=np.int64) for k in keys])
    order = np.argsort(key, kind="stable")
    return k_of[order], row_of[order]


def gather(raws: list[np.ndarray], k: np.ndarray, row: np.ndarray) -> bytes:
    """The records ``raws[k[i]][row[i]]`` back to back (``raws``: contiguous (n, L) byte arrays);
    each run of consecutive rows of one array is copied as one slice."""
    if not len(k):
        return b""
    brk = (np.flatnonzero((k[1:] != k[:-1]) | (row[1:] != row[:-1] + 1)) + 1).tolist()
    views = [memoryview(r.reshape(-1)) for r in raws]
    sizes = [r.shape[1] for r in raws]
    pieces = []
    for i0, i1 in zip([0, *brk], [*brk, len(k)], strict=True):
        kk, r0 = int(k[i0]), int(row[i0])
        pieces.append(views[kk][r0 * sizes[kk] : (r0 + i1 - i0) * sizes[kk]])
    return b"".join(pieces)
