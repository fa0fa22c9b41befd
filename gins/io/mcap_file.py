"""A minimal, fast MCAP container reader and writer (format version 0).

Only the container lives here; what the messages mean is ``gins.io.mcap_log``'s
business. Messages travel as numpy record arrays: one MCAP Message record a row,
the 31-byte record header (``MESSAGE_HEADER``) followed by the payload. The
writer puts each channel's messages in chunks of their own, so that a reader
sees a chunk as one strided array (no per-message Python work); foreign files
with interleaved channels are read by a record walk and a gather.

The reader walks the data section linearly and needs no summary, so a file cut
short (a glider losing power) is read up to the last intact record, and the
intact prefix of a cut chunk is recovered too.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT = 0x06, 0x07, 0x08, 0x09
OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x0A, 0x0B, 0x0C, 0x0D
OP_SUMMARY_OFFSET, OP_DATA_END = 0x0E, 0x0F

MESSAGE_HEADER = np.dtype({
    "names": ["_op", "_len", "_channel", "_sequence", "_log_time", "_publish_time"],
    "formats": ["u1", "<u8", "<u2", "<u4", "<u8", "<u8"],
    "offsets": [0, 1, 9, 11, 15, 23],
    "itemsize": 31,
})
MESSAGE_HEADER_SIZE = 31


class McapFormatError(ValueError):
    """The bytes are not a readable MCAP file."""


# ---------------------------------------------------------------- primitives
def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


class _Cursor:
    __slots__ = ("buf", "pos")

    def __init__(self, buf, pos: int = 0):
        self.buf, self.pos = buf, pos

    def u(self, fmt: str) -> int:
        v = struct.unpack_from(fmt, self.buf, self.pos)[0]
        self.pos += struct.calcsize(fmt)
        return v

    def bytes_(self, n: int) -> bytes:
        b = bytes(self.buf[self.pos : self.pos + n])
        if len(b) != n:
            raise McapFormatError("record shorter than its fields")
        self.pos += n
        return b

    def str_(self) -> str:
        return self.bytes_(self.u("<I")).decode("utf-8", "replace")

    def map_(self) -> dict[str, str]:
        end = self.pos + 4 + struct.unpack_from("<I", self.buf, self.pos)[0]
        self.pos += 4
        out = {}
        while self.pos < end:
            k = self.str_()
            out[k] = self.str_()
        return out


# -------------------------------------------------------------------- writer
@dataclass
class _ChunkIndex:
    start: int
    end: int
    offset: int
    length: int
    mi_offsets: dict[int, int]
    mi_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


class McapWriter:
    """Write an indexed, chunked MCAP file.

    Parameters
    ----------
    stream : binary file opened for writing
    profile : MCAP profile (``ros2``)
    compression : ``zstd``, ``lz4`` or ``""``
    chunk_bytes : target uncompressed chunk size
    level : zstd level (1 is fast; 19 makes the smallest files, ~100x slower)
    message_index : write a Message Index after each chunk (optional in the MCAP
        spec: 16 uncompressed bytes a message; chunk indexes are always written)
    """

    def __init__(self, stream: BinaryIO, profile: str = "ros2", library: str = "gins",
                 compression: str = "zstd", chunk_bytes: int = 1 << 20, level: int = 1,
                 message_index: bool = True):
        if compression not in ("zstd", "lz4", ""):
            raise ValueError(f"unknown compression {compression!r}")
        self.f = stream
        self.compression = compression
        self.chunk_bytes = chunk_bytes
        self.message_index = message_index
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, tuple[int, str, str, dict[str, str]]] = {}
        self.counts: dict[int, int] = {}
        self.chunk_index: list[_ChunkIndex] = []
        self.metadata_index: list[tuple[int, int, str]] = []
        self.t_min: int | None = None
        self.t_max: int | None = None
        self.crc = 0
        if compression == "zstd":
            import zstandard

            self._compress = zstandard.ZstdCompressor(level=level).compress
        elif compression == "lz4":
            import lz4.frame

            self._compress = lz4.frame.compress
        else:
            self._compress = bytes
        self._write(MAGIC + _record(OP_HEADER, _str(profile) + _str(library)))

    def _write(self, b: bytes) -> None:
        self.f.write(b)
        self.crc = zlib.crc32(b, self.crc)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self.schemas) + 1
        self.schemas[sid] = (name, encoding, data)
        self._write(self._schema_record(sid))
        return sid

    def _schema_record(self, sid: int) -> bytes:
        name, enc, data = self.schemas[sid]
        return _record(OP_SCHEMA, struct.pack("<H", sid) + _str(name) + _str(enc)
                       + struct.pack("<I", len(data)) + data)

    def add_channel(self, topic: str, schema_id: int, message_encoding: str = "cdr",
                    metadata: dict[str, str] | None = None) -> int:
        cid = len(self.channels) + 1
        self.channels[cid] = (schema_id, topic, message_encoding, dict(metadata or {}))
        self.counts[cid] = 0
        self._write(self._channel_record(cid))
        return cid

    def _channel_record(self, cid: int) -> bytes:
        sid, topic, enc, meta = self.channels[cid]
        return _record(OP_CHANNEL, struct.pack("<HH", cid, sid) + _str(topic) + _str(enc) + _map(meta))

    def add_messages(self, channel_id: int, records: np.ndarray, log_time: np.ndarray) -> None:
        """Write messages of one channel.

        Parameters
        ----------
        records : structured array whose first 31 bytes are ``MESSAGE_HEADER``
            (filled here) and the rest the encoded payload
        log_time : int64 ns, one per record
        """
        n = len(records)
        if n == 0:
            return
        log_time = np.asarray(log_time, dtype=np.int64)
        records["_op"] = OP_MESSAGE
        records["_len"] = records.dtype.itemsize - 9
        records["_channel"] = channel_id
        seq0 = self.counts[channel_id]
        records["_sequence"] = (np.arange(n, dtype=np.int64) + seq0) % (1 << 32)
        records["_log_time"] = log_time
        records["_publish_time"] = log_time
        self.counts[channel_id] += n
        per_chunk = max(1, self.chunk_bytes // records.dtype.itemsize)
        lo, hi = int(log_time.min()), int(log_time.max())
        self.t_min = lo if self.t_min is None else min(self.t_min, lo)
        self.t_max = hi if self.t_max is None else max(self.t_max, hi)
        size = records.dtype.itemsize
        for i in range(0, n, per_chunk):
            part = records[i : i + per_chunk]
            lt = log_time[i : i + per_chunk]
            self._write_chunk(channel_id, part.tobytes(), lt, size)

    def _write_chunk(self, cid: int, data: bytes, lt: np.ndarray, size: int) -> None:
        comp = self._compress(data)
        start, end = int(lt.min()), int(lt.max())
        body = (struct.pack("<QQQI", start, end, len(data), zlib.crc32(data))
                + _str(self.compression) + struct.pack("<Q", len(comp)))
        offset = self.f.tell()
        self._write(struct.pack("<BQ", OP_CHUNK, len(body) + len(comp)) + body)
        self._write(comp)
        length = self.f.tell() - offset
        if not self.message_index:
            self.chunk_index.append(_ChunkIndex(start, end, offset, length, {}, 0, self.compression,
                                                len(comp), len(data)))
            return
        idx = np.empty((len(lt), 2), dtype="<u8")
        idx[:, 0] = lt
        idx[:, 1] = np.arange(len(lt), dtype=np.uint64) * size
        mi_off = self.f.tell()
        raw = idx.tobytes()
        self._write(_record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(raw)) + raw))
        self.chunk_index.append(_ChunkIndex(start, end, offset, length, {cid: mi_off},
                                            self.f.tell() - mi_off, self.compression,
                                            len(comp), len(data)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        off = self.f.tell()
        rec = _record(OP_METADATA, _str(name) + _map(data))
        self._write(rec)
        self.metadata_index.append((off, len(rec), name))

    def finish(self) -> None:
        """Write the data end, the summary (schemas, channels, statistics, indexes), the footer."""
        self._write(_record(OP_DATA_END, struct.pack("<I", self.crc)))
        summary_start = self.f.tell()
        groups: list[tuple[int, bytes]] = [
            (OP_SCHEMA, b"".join(self._schema_record(s) for s in self.schemas)),
            (OP_CHANNEL, b"".join(self._channel_record(c) for c in self.channels)),
        ]
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self.counts.items())
        stats = struct.pack("<QHIIIIQQ", sum(self.counts.values()), len(self.schemas),
                            len(self.channels), 0, len(self.metadata_index), len(self.chunk_index),
                            self.t_min or 0, self.t_max or 0) + struct.pack("<I", len(counts)) + counts
        groups.append((OP_STATISTICS, _record(OP_STATISTICS, stats)))
        ci = []
        for c in self.chunk_index:
            mio = b"".join(struct.pack("<HQ", k, v) for k, v in c.mi_offsets.items())
            ci.append(_record(OP_CHUNK_INDEX, struct.pack("<QQQQ", c.start, c.end, c.offset, c.length)
                              + struct.pack("<I", len(mio)) + mio + struct.pack("<Q", c.mi_length)
                              + _str(c.compression)
                              + struct.pack("<QQ", c.compressed_size, c.uncompressed_size)))
        groups.append((OP_CHUNK_INDEX, b"".join(ci)))
        groups.append((OP_METADATA_INDEX, b"".join(
            _record(OP_METADATA_INDEX, struct.pack("<QQ", o, n) + _str(name))
            for o, n, name in self.metadata_index)))
        summary = b""
        offsets = b""
        for op, blob in groups:
            if not blob:
                continue
            offsets += _record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, summary_start + len(summary),
                                                              len(blob)))
            summary += blob
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(head, zlib.crc32(summary))
        self.f.write(summary + head + struct.pack("<I", crc) + MAGIC)


# -------------------------------------------------------------------- reader
@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class ReadReport:
    """What a read found besides messages: metadata, and what was lost."""

    profile: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False
    bytes_lost: int = 0
    file_size: int = 0
    problems: list[str] = field(default_factory=list)


MessageSink = Callable[[Channel, Schema | None, np.ndarray, np.ndarray, np.ndarray], None]


def _decompressor(compression: str):
    if compression == "":
        return lambda data, size: bytes(data)
    if compression == "zstd":
        import zstandard

        return lambda data, size: zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lambda data, size: lz4.frame.decompress(bytes(data))
    raise McapFormatError(f"unsupported chunk compression {compression!r}")


def _partial_decompress(compression: str, data) -> bytes:
    """As much of a cut compressed chunk as can be decompressed."""
    try:
        if compression == "":
            return bytes(data)
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
        if compression == "lz4":
            import lz4.frame

            d = lz4.frame.LZ4FrameDecompressor()
            return d.decompress(bytes(data))
    except Exception:
        return b""
    return b""


class McapReader:
    """Walk an MCAP file's data section and hand its messages, batched, to a sink.

    ``sink(channel, schema, records, log_time, order)`` receives, per chunk and
    channel, ``records`` as a uint8 array (n, L): message records of one length,
    the 31-byte record header followed by the payload; ``order`` numbers the
    messages in file order (records of different lengths come in separate calls).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.report = ReadReport()
        self._count = 0

    def read(self, sink: MessageSink) -> ReadReport:
        with open(self.path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            self.report.file_size = size
            if size < len(MAGIC) or fh.read(len(MAGIC)) != MAGIC:
                raise McapFormatError("not an MCAP file (bad magic bytes)")
            if size == len(MAGIC):
                self._lost(size, size, "file ends after the magic bytes")
                return self.report
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                self._walk_top(memoryview(mm), size, sink)
        return self.report

    def _lost(self, pos: int, size: int, what: str) -> None:
        self.report.truncated = True
        self.report.bytes_lost = max(self.report.bytes_lost, size - pos)
        self.report.problems.append(what)

    def _walk_top(self, buf: memoryview, size: int, sink: MessageSink) -> None:
        pos = len(MAGIC)
        loose: list[tuple[int, int, int]] = []  # unchunked messages: (channel, start, length)
        while True:
            if pos + 9 > size:
                self._lost(pos, size, f"file ends at byte {size} inside a record header")
                break
            op, ln = struct.unpack_from("<BQ", buf, pos)
            body = pos + 9
            if body + ln > size:
                if op == OP_CHUNK:
                    self._salvage_chunk(buf[body:size], sink)
                self._lost(pos, size, f"record (opcode 0x{op:02x}) at byte {pos} cut short: "
                                      f"{size - pos} bytes after it are unreadable")
                break
            if op == OP_MESSAGE:
                cid = struct.unpack_from("<H", buf, body)[0]
                loose.append((cid, pos, 9 + ln))
            else:
                if loose:
                    self._dispatch_loose(buf, loose, sink)
                    loose = []
                if op == OP_CHUNK:
                    self._chunk(buf[body : body + ln], sink)
                elif op in (OP_SCHEMA, OP_CHANNEL):
                    self._definition(op, buf[body : body + ln])
                elif op == OP_HEADER:
                    c = _Cursor(buf, body)
                    self.report.profile = c.str_()
                elif op == OP_METADATA:
                    c = _Cursor(buf, body)
                    name = c.str_()
                    self.report.metadata[name] = c.map_()
                elif op in (OP_DATA_END, OP_FOOTER):
                    break
            pos = body + ln
        if loose:
            self._dispatch_loose(buf, loose, sink)

    def _definition(self, op: int, body) -> None:
        c = _Cursor(body)
        if op == OP_SCHEMA:
            sid = c.u("<H")
            name, enc = c.str_(), c.str_()
            data = c.bytes_(c.u("<I"))
            self.schemas[sid] = Schema(sid, name, enc, data)
        else:
            cid, sid = c.u("<H"), c.u("<H")
            topic, enc = c.str_(), c.str_()
            self.channels[cid] = Channel(cid, sid, topic, enc, c.map_())

    def _chunk(self, body, sink: MessageSink) -> None:
        c = _Cursor(body)
        c.u("<Q"), c.u("<Q")
        usize, ucrc = c.u("<Q"), c.u("<I")
        comp = c.str_()
        clen = c.u("<Q")
        data = _decompressor(comp)(body[c.pos : c.pos + clen], usize)
        if len(data) != usize:
            self.report.problems.append("a chunk decompressed to an unexpected size")
        if ucrc and zlib.crc32(data) != ucrc:
            self.report.problems.append("a chunk failed its CRC check (data may be corrupt)")
        self._walk_chunk(data, sink, complete=True)

    def _salvage_chunk(self, body, sink: MessageSink) -> None:
        try:
            c = _Cursor(body)
            c.u("<Q"), c.u("<Q"), c.u("<Q"), c.u("<I")
            comp = c.str_()
            c.u("<Q")
        except (struct.error, McapFormatError):
            return
        data = _partial_decompress(comp, body[c.pos :])
        if data:
            self._walk_chunk(data, sink, complete=False)

    def _walk_chunk(self, data: bytes, sink: MessageSink, complete: bool) -> None:
        arr = np.frombuffer(data, dtype=np.uint8)
        n_bytes = len(data)
        # Fast path: a chunk holding messages of one channel, all of one length.
        if n_bytes >= 31 and data[0] == OP_MESSAGE:
            ln = struct.unpack_from("<Q", data, 1)[0]
            stride = 9 + ln
            n = n_bytes // stride
            if n and (n * stride == n_bytes or not complete) and stride >= 31:
                hdr = np.ndarray((n,), dtype=MESSAGE_HEADER, buffer=data, offset=0,
                                 strides=(stride,))
                cid = int(hdr["_channel"][0])
                if (np.all(hdr["_op"] == OP_MESSAGE) and np.all(hdr["_len"] == ln)
                        and np.all(hdr["_channel"] == cid) and cid in self.channels):
                    rec = np.lib.stride_tricks.as_strided(arr, shape=(n, stride), strides=(stride, 1))
                    self._emit(cid, rec, hdr["_log_time"].astype(np.int64), sink,
                               np.arange(self._count, self._count + n))
                    self._count += n
                    return
        # General path: walk the records one by one.
        pos = 0
        msgs: list[tuple[int, int, int]] = []
        while pos + 9 <= n_bytes:
            op, ln = struct.unpack_from("<BQ", data, pos)
            if pos + 9 + ln > n_bytes:
                break
            if op == OP_MESSAGE:
                msgs.append((struct.unpack_from("<H", data, pos + 9)[0], pos, 9 + ln))
            elif op in (OP_SCHEMA, OP_CHANNEL):
                if msgs:
                    self._dispatch(arr, msgs, sink)
                    msgs = []
                self._definition(op, memoryview(data)[pos + 9 : pos + 9 + ln])
            pos += 9 + ln
        if msgs:
            self._dispatch(arr, msgs, sink)

    def _dispatch_loose(self, buf: memoryview, loose, sink: MessageSink) -> None:
        lo = loose[0][1]
        hi = loose[-1][1] + loose[-1][2]
        arr = np.frombuffer(buf[lo:hi], dtype=np.uint8)
        self._dispatch(arr, [(c, s - lo, n) for c, s, n in loose], sink)

    def _dispatch(self, arr: np.ndarray, msgs: list[tuple[int, int, int]], sink: MessageSink) -> None:
        m = np.array(msgs, dtype=np.int64)
        order = np.arange(self._count, self._count + len(m))
        self._count += len(m)
        for cid in np.unique(m[:, 0]):
            in_ch = m[:, 0] == cid
            sel, sel_order = m[in_ch], order[in_ch]
            for length in np.unique(sel[:, 2]):
                same = sel[:, 2] == length
                rows = sel[same, 1]
                rec = arr[rows[:, None] + np.arange(length)]
                lt = np.ascontiguousarray(rec[:, 15:23]).view("<u8")[:, 0].astype(np.int64)
                self._emit(int(cid), rec, lt, sink, sel_order[same])

    def _emit(self, cid: int, rec: np.ndarray, lt: np.ndarray, sink: MessageSink,
              order: np.ndarray) -> None:
        ch = self.channels.get(cid)
        if ch is None:
            self.report.problems.append(f"messages on undeclared channel {cid} skipped")
            return
        sink(ch, self.schemas.get(ch.schema_id), rec, lt, order)
