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
    channels by log time (a channel's own order is kept), writes the chunks with
    their message indexes, the data end and the summary.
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
        return cid

    def add_messages(self, channel_id: int, records: np.ndarray, log_time: np.ndarray) -> None:
        """Queue the messages of one channel (once per channel).

        Parameters
        ----------
        records : structured array whose first 31 bytes are ``MESSAGE_HEADER``
            (filled here) and the rest the encoded payload
        log_time : int64 ns, one per record
        """
        if channel_id in self.messages:
            raise ValueError(f"messages of channel {channel_id} given twice")
        n = len(records)
        log_time = np.asarray(log_time, dtype=np.int64)
        if n and log_time.min() < 0:
            raise ValueError("log times before 1970 do not fit MCAP's unsigned timestamps")
        records["_op"] = OP_MESSAGE
        records["_len"] = records.dtype.itemsize - 9
        records["_channel"] = channel_id
        records["_sequence"] = np.arange(n, dtype=np.int64) % (1 << 32)
        records["_log_time"] = log_time
        records["_publish_time"] = log_time
        raw = np.ascontiguousarray(records).view(np.uint8).reshape(n, records.dtype.itemsize)
        self.messages[channel_id] = (raw, log_time)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        rec = _serialize(mr.Metadata(name=name, metadata=data))
        self.metadata_index.append(mr.MetadataIndex(offset=self.pos, length=len(rec), name=name))
        self._write(rec)

    def _write_chunks(self) -> None:
        cids = [c for c, (raw, _) in self.messages.items() if len(raw)]
        if not cids:
            return
        raws = [self.messages[c][0] for c in cids]
        lts = [self.messages[c][1] for c in cids]
        # merge key: a channel's running maximum keeps its own order, even when its stamps are not
        key = np.concatenate([np.maximum.accumulate(lt) for lt in lts])
        k_of = np.concatenate([np.full(len(r), k, np.int64) for k, r in enumerate(raws)])
        row_of = np.concatenate([np.arange(len(r), dtype=np.int64) for r in raws])
        size_of = np.array([r.shape[1] for r in raws], np.int64)
        order = np.argsort(key, kind="stable")
        k_o, row_o = k_of[order], row_of[order]
        lt_o = np.concatenate(lts)[order]
        size_o = size_of[k_o]
        end_o = np.cumsum(size_o)
        start_o = end_o - size_o
        chunk_o = start_o // self.chunk_bytes
        brk = np.flatnonzero((k_o[1:] != k_o[:-1]) | (row_o[1:] != row_o[:-1] + 1)
                             | (chunk_o[1:] != chunk_o[:-1])) + 1
        run_start = np.concatenate([[0], brk])
        run_end = np.concatenate([brk, [len(order)]])
        chunk_first = np.flatnonzero(np.concatenate([[True], chunk_o[1:] != chunk_o[:-1]]))
        chunk_last = np.concatenate([chunk_first[1:], [len(order)]])
        views = [memoryview(r.reshape(-1)) for r in raws]
        r = 0
        for a, b in zip(chunk_first.tolist(), chunk_last.tolist(), strict=True):
            pieces = []
            while r < len(run_start) and run_start[r] < b:
                i0, i1 = int(run_start[r]), int(run_end[r])
                k, L = int(k_o[i0]), int(size_o[i0])
                r0 = int(row_o[i0])
                pieces.append(views[k][r0 * L : (r0 + i1 - i0) * L])
                r += 1
            self._write_chunk(b"".join(pieces), lt_o[a:b], start_o[a:b] - start_o[a], k_o[a:b], cids)

    def _write_chunk(self, data: bytes, lt: np.ndarray, offsets: np.ndarray, k: np.ndarray,
                     cids: list[int]) -> None:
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
        for kk in np.unique(k).tolist():
            sel = k == kk
            idx = np.empty((int(sel.sum()), 2), dtype="<u8")
            idx[:, 0] = lt[sel]
            idx[:, 1] = offsets[sel]
            raw = idx.tobytes()
            mi_offsets[cids[kk]] = self.pos
            self._write(struct.pack("<BQHI", OP_MESSAGE_INDEX, 6 + len(raw), cids[kk], len(raw)) + raw)
        self.chunk_index.append(mr.ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=offset, chunk_length=length,
            message_index_offsets=mi_offsets, message_index_length=self.pos - mi_start,
            compression=self.compression, compressed_size=len(comp), uncompressed_size=len(data)))

    def finish(self) -> None:
        """Write the chunks, the data end, the summary (schemas, channels, statistics, indexes), the footer."""
        self._write_chunks()
        self._write(_serialize(mr.DataEnd(data_section_crc=self.crc)))
        summary_start = self.pos
        counts = {c: len(raw) for c, (raw, _) in self.messages.items()}
        lts = [lt for _, lt in self.messages.values() if len(lt)]
        stats = mr.Statistics(
            message_count=sum(counts.values()), schema_count=len(self.schemas),
            channel_count=len(self.channels), attachment_count=0, metadata_count=len(self.metadata_index),
            chunk_count=len(self.chunk_index),
            message_start_time=min((int(lt.min()) for lt in lts), default=0),
            message_end_time=max((int(lt.max()) for lt in lts), default=0),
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
