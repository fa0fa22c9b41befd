"""Reading an MCAP file (format version 0): its messages batched into numpy arrays.

Only the container lives here; what the messages mean is ``gins.io.mcap_log``'s
business. Messages travel as numpy arrays: one MCAP Message record a row, the
31-byte record header (``MESSAGE_HEADER``) followed by the payload.

The container is split by job: ``gins.io.mcap_format`` (opcodes, caps, the record
primitives shared with the writer), ``gins.io.mcap_write`` (``McapWriter``), this
module (the reader: the summary, the indexed path of an intact file, the record walk
of a file without a usable summary, chunk decoding) and ``gins.io.mcap_resync`` (what
the walk recovers past a damaged length or a cut). The names of all four are also
importable from here.

What is hand-written, because it is where the time goes: the chunk and
message-index bytes (read as whole arrays) and the framing of records (opcode,
length), which is also where every length read from the file is checked against
the bytes that are really there. Everything else (header, schemas, channels,
metadata, statistics, chunk indexes, summary offsets, footer) is parsed by the
official ``mcap`` package's record classes, each on the bounded bytes of one record.

Reading never trusts the file:

- the file is read by position (``os.pread``), a record or a chunk (with its
  message indexes) at a time: memory is one chunk, whatever the file's size, and
  nothing outlives a read but copies of its bytes;
- a file with a valid summary (its CRC checked) is read chunk by chunk from its
  chunk index, so a damaged region between chunks costs only what it holds;
  otherwise the data section is walked record by record, which also reads a file
  cut short (a glider losing power) up to its last intact record and the
  decodable prefix of a cut chunk; a record whose length points past the end of
  the file is resynchronized on: the walk goes on at the next plausible chunk
  (header consistent, decompresses, CRC), the skipped bytes and messages said;
- a chunk whose CRC fails is dropped and its messages counted as lost (unless
  ``ignore_crc``); the data-section and summary CRCs are checked when present;
- a chunk is decompressed only up to the size its header gives, at most
  ``MAX_CHUNK_BYTES``, and must come out at exactly that size;
- every loop advances by at least one record header, so it ends within the file.

What was lost (messages, bytes, time span) is in ``ReadReport.problems``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np
from mcap import records as mr

from gins.io.mcap_format import (
    _DATA_END_SIZE,
    _FOOTER_SIZE,
    MAGIC,
    MAX_CHUNK_BYTES,
    MAX_COMPRESSION_RATIO,
    MAX_HELD_BYTES,
    MESSAGE_HEADER,
    MESSAGE_HEADER_SIZE,
    MIN_MESSAGE_BODY,
    OP_ATTACHMENT,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    OP_SUMMARY_OFFSET,
    McapFormatError,
    _Damaged,
    _max_chunk_record,
    _parse,
    _u64s,
    crc32,
    when,
)
from gins.io.mcap_resync import Resync
from gins.io.mcap_write import McapWriter

__all__ = [  # the container's names, also from here (the reader's module, as before the split)
    "MAGIC", "MAX_CHUNK_BYTES", "MAX_COMPRESSION_RATIO", "MAX_HELD_BYTES", "MESSAGE_HEADER", "MESSAGE_HEADER_SIZE",
    "MIN_MESSAGE_BODY", "OP_ATTACHMENT", "OP_ATTACHMENT_INDEX", "OP_CHANNEL", "OP_CHUNK", "OP_CHUNK_INDEX",
    "OP_DATA_END", "OP_FOOTER", "OP_HEADER", "OP_MESSAGE", "OP_MESSAGE_INDEX", "OP_METADATA", "OP_METADATA_INDEX",
    "OP_SCHEMA", "OP_STATISTICS", "OP_SUMMARY_OFFSET", "Channel", "McapFormatError", "McapReader", "McapWriter",
    "MessageSink", "ReadReport", "Schema", "when",
]

def _bad_chunk_indexes(chunks, statistics, data_end: int) -> str:
    """Why a summary's chunk indexes cannot be trusted ('' if they can): each chunk once, none
    overlapping another or past the data with the message indexes that follow it (each of its
    message index offsets within them), as many as the statistics count. A summary that lists a
    chunk 2000 times would otherwise read it 2000 times."""
    for c in chunks:
        end = c.chunk_start_offset + c.chunk_length
        outside = [o for o in c.message_index_offsets.values() if not end <= o < end + c.message_index_length]
        if outside:
            return (f"give message indexes outside the {c.message_index_length} bytes after the chunk at byte "
                    f"{c.chunk_start_offset} (byte {outside[0]})")
    spans = sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length + c.message_index_length)
                   for c in chunks)
    for (a0, a1), (b0, _) in zip(spans, spans[1:], strict=False):
        if b0 < a1:
            return f"repeat or overlap (bytes {a0}-{a1} and {b0})"
    if spans and spans[-1][1] > data_end:
        return f"point past the data (byte {spans[-1][1]})"
    if statistics is not None and statistics.chunk_count != len(chunks):
        return f"number {len(chunks)}, the statistics {statistics.chunk_count}"
    return ""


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
    """What a read found besides messages: header, metadata, and what was lost.

    ``problems`` are full sentences (byte positions, message counts, time spans);
    ``messages_lost`` counts the messages known to be lost (dropped chunks,
    undecodable records), ``bytes_lost`` the bytes that could not be read.
    """

    profile: str = ""
    library: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False
    bytes_lost: int = 0
    messages_lost: int = 0
    file_size: int = 0
    indexed: bool = False
    late: int = 0
    problems: list[str] = field(default_factory=list)


MessageSink = Callable[[Channel, Schema | None, np.ndarray, np.ndarray, np.ndarray], None]


def _rows(arr: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    """Rows ``arr[s : s + length]`` for each start, as an (n, length) array: a strided view when
    the records are back to back, else one copy of the rows picked from a sliding window (records
    of channels interleaved in a chunk make many short runs: a view per run cost 10 us each)."""
    if len(starts) == 1 or np.all(np.diff(starts) == length):
        return np.lib.stride_tricks.as_strided(arr[int(starts[0]):], shape=(len(starts), length),
                                               strides=(length, 1))
    return np.lib.stride_tricks.sliding_window_view(arr, length)[np.asarray(starts, np.int64)]


class _File:
    """An open file read by position (``os.pread``): every read is a copy of the bytes asked for,
    so memory is what one read asks for (a record, a chunk), never the file's size, and no view of
    the file outlives a read."""

    def __init__(self, fh: BinaryIO):
        self.fd = fh.fileno()
        self.size = os.fstat(self.fd).st_size

    def read(self, pos: int, n: int) -> bytes:
        """The ``n`` bytes at ``pos`` (fewer only where the file ends)."""
        n = max(0, min(n, self.size - pos))
        parts, got = [], 0
        while got < n:
            b = os.pread(self.fd, n - got, pos + got)
            if not b:
                break
            parts.append(b)
            got += len(b)
        return parts[0] if len(parts) == 1 else b"".join(parts)


class McapReader(Resync):
    """Read an MCAP file's messages, batched, into a sink; never trusts a length.

    ``sink(channel, schema, records, log_time, order)`` receives, per chunk and
    channel, ``records`` as a uint8 array (n, L): message records of one length,
    the 31-byte record header followed by the payload; ``order`` numbers the
    messages in file order (records of different lengths come in separate calls).
    The file is read a record or a chunk at a time (``os.pread``): memory is one
    chunk (at most ``MAX_CHUNK_BYTES`` decompressed), whatever the file's size.

    Parameters
    ----------
    path : the file
    ignore_crc : read chunks whose CRC fails (said in the problems) instead of dropping them
    """

    def __init__(self, path: str | os.PathLike, ignore_crc: bool = False):
        self.path = os.fspath(path)
        self.ignore_crc = ignore_crc
        self._f: _File | None = None
        self._on_chunk: Callable[[], None] | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.report = ReadReport()
        self._count = 0
        self._chunks_lost = 0
        self._undeclared: dict[int, tuple[int, int, int]] = {}   # channel: (messages, first, last log time)
        # messages of channels not (yet) declared, kept until the summary's definitions are read
        self._held: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self._held_bytes = 0
        self._last_time: int | None = None
        self._records = 0    # top-level records framed (their length within the file)
        self._handed = 0     # messages handed to the sink
        self._first_loss = ""   # the first problem that lost messages or bytes
        self._summary_start = 0   # where the footer puts the summary (0: no footer), until its definitions are read
        # messages per channel as the summary's statistics claim them (a size hint, not trusted)
        self.message_counts: dict[int, int] = {}

    # ------------------------------------------------------------ top level
    def read(self, sink: MessageSink, on_chunk: Callable[[], None] | None = None) -> ReadReport:
        """Read every message into ``sink``; ``on_chunk()`` is called after each chunk's messages
        (a streaming caller hands them on there)."""
        with open(self.path, "rb") as fh:
            self._f = _File(fh)
            self._sink, self._on_chunk = sink, on_chunk
            try:
                self._read_file()
            finally:
                self._f = None
        self._release_held()
        for cid, (n, t0, t1) in sorted(self._undeclared.items()):
            self._lose(n, f"{n} messages on channel {cid} ({when(t0)} to {when(t1)}), which no Channel record "
                          "declares, skipped")
        self._check_something_read()
        return self.report

    def _check_something_read(self) -> None:
        """The reading contract (docs/data-model.md, "Reading a damaged file"): a file of which no
        record can be read, or a damaged file of which no message can be read, is an error
        (``McapFormatError``); a file that is whole, or whose damage cost no message, is read,
        messages or none (an MCAP file of a header, a data end and a summary is an empty log)."""
        r = self.report
        if not self._records:
            if r.file_size == len(MAGIC):
                raise McapFormatError("no readable record: the file holds only the MCAP magic bytes")
            why = f" ({r.problems[0]})" if r.problems else ""
            raise McapFormatError(f"no readable record in the {r.file_size - len(MAGIC)} bytes after the "
                                  f"MCAP magic{why}")
        if not self._handed and (r.messages_lost or r.truncated or r.bytes_lost or self._chunks_lost):
            more = f" (and {len(r.problems) - 1} more problems)" if len(r.problems) > 1 else ""
            cut = "the file is truncated: " if r.truncated else ""
            raise McapFormatError(f"no message could be read: {cut}{self._first_loss or r.problems[0]}{more}")

    def _release_held(self) -> None:
        """Hand on the held messages whose channel is now declared (by the summary read after a
        damaged definition); ``report.late`` counts them: they come after later messages."""
        held, self._held = self._held, []
        for cid, rec, lt, order in held:
            if cid in self.channels:
                self.report.late += len(rec)
                self._emit(cid, rec, lt, order)
            else:
                self._undeclare(cid, lt)
        if self.report.late:
            self._chunk_done()

    def _undeclare(self, cid: int, lt: np.ndarray) -> None:
        """Count messages (log times ``lt``) of a channel no Channel record declares."""
        if not len(lt):
            return
        n, t0, t1 = self._undeclared.get(cid, (0, int(lt.min()), int(lt.max())))
        self._undeclared[cid] = (n + len(lt), min(t0, int(lt.min())), max(t1, int(lt.max())))

    def _read_file(self) -> None:
        size = self._f.size
        self.report.file_size = size
        if size < len(MAGIC) or self._f.read(0, len(MAGIC)) != MAGIC:
            raise McapFormatError("not an MCAP file (bad magic bytes)")
        summary = self._summary()
        if summary is not None and summary["statistics"] is not None:
            self.message_counts = dict(summary["statistics"].channel_message_counts)
        if summary is not None and summary["chunks"]:
            self.report.indexed = True
            self._records += 1   # the footer, the summary
            self._read_indexed(summary)
        else:
            self._read_linear()

    def _chunk_done(self) -> None:
        if self._on_chunk is not None:
            self._on_chunk()

    def _problem(self, what: str) -> None:
        if len(self.report.problems) < 50:
            self.report.problems.append(what)
        elif len(self.report.problems) == 50:
            self.report.problems.append("more problems not listed")

    def _lose(self, messages: int, what: str) -> None:
        self.report.messages_lost += messages
        self._first_loss = self._first_loss or what
        self._problem(what)

    def _cut(self, pos: int, size: int, what: str) -> None:
        self.report.truncated = True
        self.report.bytes_lost += size - pos
        after = f"; messages after {when(self._last_time)} lost" if self._last_time is not None else ""
        rest = f": the last {size - pos} bytes are unreadable" if size > pos else " (cut at a record's end)"
        self._first_loss = self._first_loss or f"{what}{rest}{after}"
        self._problem(f"{what}{rest}{after}")

    @staticmethod
    def _frame_in(buf: bytes, pos: int, end: int) -> tuple[int, int, int]:
        """(opcode, body start, body end) of the record at ``pos`` of ``buf``; _Damaged unless it
        fits before ``end``."""
        if pos < 0 or pos + 9 > end:
            raise _Damaged(f"no record header at byte {pos}")
        op, ln = struct.unpack_from("<BQ", buf, pos)
        if ln > end - pos - 9:
            raise _Damaged(f"record at byte {pos} (opcode 0x{op:02x}) claims {ln} bytes, "
                           f"more than the {end - pos - 9} left")
        return op, pos + 9, pos + 9 + ln

    def _record(self, pos: int, cap: int = MAX_CHUNK_BYTES) -> tuple[int, bytes]:
        """(opcode, body) of the record at byte ``pos`` of the file; _Damaged unless it fits in the
        file and in ``cap`` bytes."""
        size = self._f.size
        if pos < 0 or pos + 9 > size:
            raise _Damaged(f"no record header at byte {pos}")
        op, ln = struct.unpack("<BQ", self._f.read(pos, 9))
        if ln > size - pos - 9:
            raise _Damaged(f"record at byte {pos} (opcode 0x{op:02x}) claims {ln} bytes, "
                           f"more than the {size - pos - 9} left")
        if ln > cap:
            raise _Damaged(f"record at byte {pos} (opcode 0x{op:02x}) claims {ln} bytes, more than gins reads "
                           f"({cap})")
        return op, self._f.read(pos + 9, ln)

    # --------------------------------------------------------------- summary
    def _summary(self) -> dict | None:
        """Schemas, channels, chunk and metadata indexes from a summary whose CRC checks, else None."""
        size = self._f.size
        foot = size - len(MAGIC) - _FOOTER_SIZE
        if foot < len(MAGIC):
            return None
        tail = self._f.read(foot, _FOOTER_SIZE + len(MAGIC))
        if tail[-len(MAGIC):] != MAGIC or tail[0] != OP_FOOTER:
            return None
        try:
            f = _parse(mr.Footer, tail[9:_FOOTER_SIZE])
        except Exception:
            return None
        if f.summary_start == 0:
            return None
        if not len(MAGIC) + _DATA_END_SIZE <= f.summary_start <= foot:
            self._problem(f"the footer's summary offset {f.summary_start} lies outside the file; "
                          "summary ignored, records read one by one")
            return None
        self._summary_start = f.summary_start
        if foot - f.summary_start > MAX_CHUNK_BYTES:
            self._problem(f"the summary section claims {foot - f.summary_start} bytes, more than gins reads "
                          f"({MAX_CHUNK_BYTES}); summary ignored, records read one by one")
            return None
        # the summary and the footer up to its CRC, which covers them
        buf = self._f.read(f.summary_start, foot + _FOOTER_SIZE - 4 - f.summary_start)
        if f.summary_crc and crc32(buf) != f.summary_crc:
            self._problem("the summary section fails its CRC; summary ignored, records read one by one")
            return None
        out: dict = {"chunks": [], "metadata": [], "statistics": None, "schemas": {}, "channels": {}}
        pos = 0
        end = (f.summary_offset_start if f.summary_start <= f.summary_offset_start <= foot else foot) - f.summary_start
        try:
            while pos < end:
                op, b0, b1 = self._frame_in(buf, pos, end)
                body = buf[b0:b1]
                if op == OP_SCHEMA:
                    s = _parse(mr.Schema, body)
                    out["schemas"][s.id] = s
                elif op == OP_CHANNEL:
                    c = _parse(mr.Channel, body)
                    out["channels"][c.id] = c
                elif op == OP_CHUNK_INDEX:
                    out["chunks"].append(_parse(mr.ChunkIndex, body))
                elif op == OP_METADATA_INDEX:
                    out["metadata"].append(_parse(mr.MetadataIndex, body))
                elif op == OP_STATISTICS:
                    out["statistics"] = _parse(mr.Statistics, body)
                pos = b1
        except MemoryError:
            raise
        except Exception as exc:
            self._problem(f"the summary section is unreadable ({exc}); records read one by one")
            return None
        bad = _bad_chunk_indexes(out["chunks"], out["statistics"], foot)
        if bad:
            self._problem(f"the summary's chunk indexes {bad}; summary ignored, records read one by one")
            return None
        # the data end sits right before the summary
        de = f.summary_start - _DATA_END_SIZE
        rec = self._f.read(de, _DATA_END_SIZE)
        if rec[0] == OP_DATA_END and struct.unpack_from("<Q", rec, 1)[0] == 4:
            self._check_data_crc(de, struct.unpack_from("<I", rec, 9)[0])
        return out

    def _check_data_crc(self, data_end: int, want: int) -> None:
        """The CRC of the bytes before the data end record at ``data_end``, read 16 MiB at a time."""
        if not want:
            return
        crc, step = 0, 1 << 24
        for a in range(0, data_end, step):
            crc = crc32(self._f.read(a, min(step, data_end - a)), crc)
        if crc != want:
            self._problem("the data section fails its CRC (the file was damaged; chunks are checked "
                          "by their own CRCs)")

    # ------------------------------------------------------- indexed reading
    def _read_indexed(self, summary: dict) -> None:
        for rec in (*summary["schemas"].values(), *summary["channels"].values()):
            self._declare(rec)
        try:
            op, body = self._record(len(MAGIC))
            if op == OP_HEADER:
                self._header(body)
        except MemoryError:
            raise
        except Exception:
            self._problem("the header record is unreadable")
        read_to = 0
        for m in sorted(summary["metadata"], key=lambda m: m.offset):
            if m.offset < read_to:   # a summary listing one record many times would read it as often
                self._problem(f"the summary's metadata index {m.name!r} repeats or overlaps another (byte "
                              f"{m.offset}); skipped")
                continue
            read_to = m.offset + max(m.length, 9)
            try:
                op, body = self._record(m.offset)
                if op != OP_METADATA:
                    raise _Damaged(f"no metadata record at byte {m.offset}")
                md = _parse(mr.Metadata, body)
                self.report.metadata[md.name] = dict(md.metadata)
            except MemoryError:
                raise
            except Exception as exc:
                self._problem(f"metadata {m.name!r} unreadable ({exc})")
        for ci in sorted(summary["chunks"], key=lambda c: c.chunk_start_offset):
            span = f"{when(ci.message_start_time)} to {when(ci.message_end_time)}"
            base = ci.chunk_start_offset
            # the chunk and its message indexes, which follow it, in one read
            region = self._f.read(base, min(ci.chunk_length, _max_chunk_record())
                                  + min(ci.message_index_length, MAX_CHUNK_BYTES))
            mi = self._message_indexes(region, base, ci.message_index_offsets)
            try:
                b1 = self._indexed_chunk_end(region, base, ci.chunk_length, span)
                self._chunk(region, base, 9, b1, mi, ci)
            except _Damaged as exc:
                n = sum(len(v) for v in mi.values()) if mi else 0
                self._lose(n, f"{exc}: {n or 'its'} messages ({span}) lost")
            del region
            self._chunk_done()

    def _indexed_chunk_end(self, region: bytes, base: int, length: int, span: str) -> int:
        """End (in ``region``, the file's bytes from ``base``) of the chunk record the chunk index
        puts at ``base`` with ``length`` bytes; a record length that disagrees with the index
        (damaged: the summary's CRC checked) is said, and the index's used (the chunk's own
        sizes and CRC are still checked)."""
        if len(region) < 9 or region[0] != OP_CHUNK:
            raise _Damaged(f"the chunk index points at byte {base}, where no chunk is")
        if length > _max_chunk_record():
            raise _Damaged(f"the chunk at byte {base} claims {length} bytes, more than gins reads "
                           f"({_max_chunk_record()})")
        if length > len(region) or length < 9:
            raise _Damaged(f"the chunk at byte {base} is cut short: its chunk index gives {length} bytes, "
                           f"the file holds {len(region)}")
        ln = struct.unpack_from("<Q", region, 1)[0]
        if ln != length - 9:
            self._problem(f"the chunk at byte {base} ({span}) has a damaged record length ({ln} bytes); read "
                          f"with the {length - 9} bytes its chunk index gives")
        return length

    def _message_indexes(self, region: bytes, base: int, offsets: dict[int, int]) -> dict[int, np.ndarray] | None:
        """{channel: (n, 2) uint64 (log time, offset)} of one chunk, or None if any is unreadable;
        each index is found in ``region`` (the file's bytes from ``base``) or read from the file."""
        out = {}
        for cid, off in offsets.items():
            try:
                rel = off - base
                if 0 <= rel and rel + 9 <= len(region):
                    op, b0, b1 = self._frame_in(region, rel, len(region))
                    got = self._parse_mi(region, b0, b1) if op == OP_MESSAGE_INDEX else None
                else:
                    op, body = self._record(off)
                    got = self._parse_mi(body, 0, len(body)) if op == OP_MESSAGE_INDEX else None
            except _Damaged:
                return None
            if got is None or got[0] != cid:
                return None
            out[cid] = got[1]
        return out

    @staticmethod
    def _parse_mi(buf: bytes, b0: int, b1: int) -> tuple[int, np.ndarray] | None:
        if b1 - b0 < 6:
            return None
        cid, n = struct.unpack_from("<HI", buf, b0)
        if n % 16 or n > b1 - b0 - 6:
            return None
        return cid, np.frombuffer(buf, dtype="<u8", count=n // 8, offset=b0 + 6).reshape(-1, 2)

    # -------------------------------------------------------- linear reading
    def _read_linear(self) -> None:
        f = self._f
        size = f.size
        pos = len(MAGIC)
        pending: tuple[int, bytes | None, int] | None = None   # a chunk: (position, body, length)
        mi: dict[int, np.ndarray] | None = {}
        loose = bytearray()                      # unchunked message records, back to back
        at: list[tuple[int, int, int]] = []      # and where each is in ``loose``: (channel, start, length)

        def flush():
            nonlocal pending, loose, at
            if pending is not None:
                cpos, body, ln = pending
                try:
                    if body is None:
                        t0, t1 = struct.unpack("<QQ", f.read(cpos + 9, 16))
                        raise _Damaged(f"the chunk at byte {cpos} ({when(t0)} to {when(t1)}) claims {ln} bytes, "
                                       f"more than gins reads ({_max_chunk_record()})")
                    self._chunk(body, cpos, 0, len(body), mi)
                except _Damaged as exc:
                    n = sum(len(v) for v in mi.values()) if mi else 0   # the index that follows the chunk
                    self._lose(n, f"{exc}: {f'its {n}' if n else 'an unknown number of its'} messages lost")
                    self._chunks_lost += 1
                pending = None
            if at:
                self._dispatch(np.frombuffer(bytes(loose), np.uint8), at)
                loose, at = bytearray(), []
            self._chunk_done()

        while True:
            if pos + 9 > size:
                flush()
                if pos < size:
                    self._cut(pos, size, f"the file ends at byte {size}, inside a record header")
                else:
                    self._cut(pos, size, f"the file ends at byte {size}, before its data end and summary")
                break
            op, ln = struct.unpack("<BQ", f.read(pos, 9))
            b0, b1 = pos + 9, pos + 9 + ln
            self._records += ln <= size - b0
            if ln > size - b0:
                flush()
                q = self._resync(pos + 1)
                if q is not None:
                    self._skip(pos, op, ln, q)
                    pos = q
                    continue
                if op == OP_CHUNK:
                    self._salvage_chunk(b0, size)
                self._cut(pos, size, f"the record at byte {pos} (opcode 0x{op:02x}) is cut short or its "
                                     f"length ({ln} bytes) is damaged")
                break
            if op == OP_MESSAGE_INDEX and pending is not None:
                got = self._parse_mi(f.read(b0, ln), 0, ln) if ln <= MAX_CHUNK_BYTES else None
                if got is None or mi is None or got[0] in mi:
                    mi = None  # an unusable index: the chunk is walked instead
                else:
                    mi[got[0]] = got[1]
                pos = b1
                continue
            if op != OP_MESSAGE or pending is not None or len(loose) >= 1 << 22:
                flush()
            if op == OP_CHUNK:
                pending, mi = (pos, f.read(b0, ln) if ln <= _max_chunk_record() else None, ln), {}
            elif op == OP_MESSAGE:
                if ln < MIN_MESSAGE_BODY:
                    self._lose(1, f"the message record at byte {pos} is shorter than a message header; skipped")
                elif ln > MAX_CHUNK_BYTES:
                    self._lose(1, f"the message record at byte {pos} claims {ln} bytes, more than gins reads; "
                                  "skipped")
                else:
                    rec = f.read(pos, 9 + ln)
                    at.append((struct.unpack_from("<H", rec, 9)[0], len(loose), 9 + ln))
                    loose += rec
            elif op in (OP_DATA_END, OP_FOOTER):
                if op == OP_DATA_END and ln >= 4:
                    self._check_data_crc(pos, struct.unpack("<I", f.read(b0, 4))[0])
                if op == OP_DATA_END and self._held:
                    self._summary_definitions(b1)
                if f.read(size - len(MAGIC), len(MAGIC)) != MAGIC:
                    lost = ("no messages lost" if not (self.report.messages_lost or self._chunks_lost) else
                            "the losses above aside, nothing more lost")
                    self._problem(f"the file ends without its footer or its footer is damaged ({lost}; readers "
                                  "that seek by the index cannot open it)")
                break
            else:
                self._other_record(op, pos, b0, ln)
            pos = b1

    def _other_record(self, op: int, pos: int, b0: int, ln: int) -> None:
        if op not in (OP_SCHEMA, OP_CHANNEL, OP_HEADER, OP_METADATA):
            return   # attachments, indexes, statistics, records of later versions: not needed
        try:
            if ln > MAX_CHUNK_BYTES:
                raise _Damaged(f"it claims {ln} bytes, more than gins reads ({MAX_CHUNK_BYTES})")
            body = self._f.read(b0, ln)
            if op in (OP_SCHEMA, OP_CHANNEL):
                self._definition(op, body)
            elif op == OP_HEADER:
                self._header(body)
            else:
                md = _parse(mr.Metadata, body)
                self.report.metadata[md.name] = dict(md.metadata)
        except MemoryError:
            raise
        except Exception as exc:
            self._problem(f"the record at byte {pos} (opcode 0x{op:02x}) is unreadable ({exc}); skipped")

    def _header(self, body) -> None:
        h = _parse(mr.Header, body)
        self.report.profile, self.report.library = h.profile, h.library

    def _definition(self, op: int, body, replace: bool = True) -> None:
        """Declare the schema or channel of a record body (``replace``: over an earlier one of its id)."""
        self._declare(_parse(mr.Schema if op == OP_SCHEMA else mr.Channel, body), replace)

    def _declare(self, r: mr.Schema | mr.Channel, replace: bool = True) -> None:
        if isinstance(r, mr.Schema):
            if replace or r.id not in self.schemas:
                self.schemas[r.id] = Schema(r.id, r.name, r.encoding, bytes(r.data))
        elif replace or r.id not in self.channels:
            self.channels[r.id] = Channel(r.id, r.schema_id, r.topic, r.message_encoding, dict(r.metadata))

    def _summary_definitions(self, pos: int) -> None:
        """Schemas and channels of the summary section from byte ``pos`` (after the data end) to the
        footer: a file whose footer is lost, or whose summary fails its CRC, still declares there the
        channels a damaged chunk declared (writers such as mcap's put the definitions in chunks)."""
        size = self._f.size
        while pos + 9 <= size:
            try:
                op, body = self._record(pos)
            except _Damaged:
                return
            if op == OP_FOOTER:
                return
            try:
                if op in (OP_SCHEMA, OP_CHANNEL):
                    self._definition(op, body, replace=False)
            except MemoryError:
                raise
            except Exception:
                pass   # a damaged definition: its channel's messages are counted as undeclared
            pos += 9 + len(body)

    # ---------------------------------------------------------------- chunks
    @staticmethod
    def _chunk_header(buf: bytes, b0: int, b1: int) -> tuple[int, int, int, int, str, int, int]:
        """(start, end, uncompressed size, crc, compression, compressed size, data start)."""
        if b1 - b0 < 32:
            raise _Damaged("a chunk header is cut short")
        start, end, usize, ucrc, n = struct.unpack_from("<QQQII", buf, b0)
        p = b0 + 32
        if n > b1 - p:
            raise _Damaged("a chunk header is damaged")
        comp = buf[p : p + n].decode("utf-8", "replace")
        p += n
        if p + 8 > b1:
            raise _Damaged("a chunk header is cut short")
        csize = struct.unpack_from("<Q", buf, p)[0]
        return start, end, usize, ucrc, comp, csize, p + 8

    def _chunk(self, buf: bytes, pos: int, b0: int, b1: int, mi: dict[int, np.ndarray] | None,
               index: mr.ChunkIndex | None = None) -> None:
        """The messages of the chunk record whose body is ``buf[b0:b1]`` (at byte ``pos`` of the file),
        located by its message indexes ``mi`` if they fit; ``index``: its chunk index, whose sizes and
        compression its header must repeat (else the header is damaged, its CRC field with it)."""
        start, end, usize, ucrc, comp, csize, d0 = self._chunk_header(buf, b0, b1)
        span = f"{when(start)} to {when(end)}"
        n_idx = sum(len(v) for v in mi.values()) if mi else 0
        what = f"the chunk at byte {pos} ({span}"
        if index is not None and (usize, csize, comp) != (index.uncompressed_size, index.compressed_size,
                                                          index.compression):
            raise _Damaged(f"the chunk at byte {pos} has a damaged header (sizes {usize}, {csize}, compression "
                           f"{comp!r}; its chunk index gives {index.uncompressed_size}, {index.compressed_size}, "
                           f"{index.compression!r})")
        if csize > b1 - d0:
            raise _Damaged(f"{what}) holds fewer bytes than its header says")
        if usize > MAX_CHUNK_BYTES:
            raise _Damaged(f"{what}) claims {usize} bytes uncompressed, more than gins accepts "
                           f"({MAX_CHUNK_BYTES})")
        if comp and usize > MAX_COMPRESSION_RATIO * max(csize, 1) and usize > 1 << 20:
            raise _Damaged(f"{what}) claims {usize} bytes from {csize} compressed, a ratio no log reaches "
                           f"(more than {MAX_COMPRESSION_RATIO}: a decompression bomb)")
        data = self._decompress(comp, buf, d0, d0 + csize, usize, what)
        if self._dropped_by_crc(data, ucrc, n_idx, f"{what})"):
            return
        before = self._count
        self._walk_chunk(data, mi, complete=True, where=f"{what})")
        if self._count - before < n_idx:   # its message indexes list more than it holds
            n = n_idx - (self._count - before)
            self._lose(n, f"{what}) holds {self._count - before} of the {n_idx} messages its message indexes "
                          f"list: {n} lost")

    def _dropped_by_crc(self, data: bytes, ucrc: int, n_idx: int, where: str) -> bool:
        """True if a whole chunk's data fail its CRC (``ucrc``; 0: none written) and are dropped,
        their messages (``n_idx`` from its indexes, else counted) lost; read anyway with
        ``ignore_crc``. Said either way."""
        if not ucrc or crc32(data) == ucrc:
            return False
        n = n_idx or self._count_records(data)
        if not self.ignore_crc:
            self._lose(n, f"{where} fails its CRC: {n} messages dropped (--ignore-crc reads them)")
            return True
        self._problem(f"{where} fails its CRC; its {n} messages read anyway (--ignore-crc)")
        return False

    def _decompress(self, comp: str, buf: bytes, d0: int, d1: int, usize: int, what: str) -> bytes:
        try:
            if comp == "":
                data = buf[d0:d1]
            elif comp == "zstd":
                import zstandard

                src = buf[d0:d1]
                declared = zstandard.frame_content_size(src)
                if declared > usize:
                    raise _Damaged(f"{what}) decompresses to more bytes than its header says")
                data = zstandard.ZstdDecompressor().decompress(src, max_output_size=usize)
            elif comp == "lz4":
                import lz4.frame

                data = lz4.frame.LZ4FrameDecompressor().decompress(buf[d0:d1], max_length=usize)
            else:
                raise _Damaged(f"{what}) uses compression {comp!r}, which gins does not read")
        except _Damaged:
            raise
        except MemoryError:
            raise
        except Exception as exc:
            raise _Damaged(f"{what}) does not decompress ({exc})") from None
        if len(data) != usize:
            raise _Damaged(f"{what}) decompresses to {len(data)} bytes, not the {usize} its header says")
        return data

    @staticmethod
    def _count_records(data: bytes) -> int:
        n, pos = 0, 0
        while pos + 9 <= len(data):
            op, ln = struct.unpack_from("<BQ", data, pos)
            n += op == OP_MESSAGE
            pos += 9 + ln
        return n

    def _walk_chunk(self, data: bytes, mi: dict[int, np.ndarray] | None, complete: bool,
                    where: str = "a chunk") -> None:
        """Messages of a decompressed chunk (``where``: the chunk and its time span, for problems)."""
        arr = np.frombuffer(data, dtype=np.uint8)
        n_bytes = len(data)
        if mi and self._from_index(arr, mi):
            return
        # A chunk holding messages of one channel, all of one length (gins before message indexes).
        if n_bytes >= MESSAGE_HEADER_SIZE and data[0] == OP_MESSAGE:
            stride = 9 + struct.unpack_from("<Q", data, 1)[0]
            n = n_bytes // stride if stride >= MESSAGE_HEADER_SIZE else 0
            if n and (n * stride == n_bytes or not complete):
                hdr = np.ndarray((n,), dtype=MESSAGE_HEADER, buffer=data, offset=0, strides=(stride,))
                cid = int(hdr["_channel"][0])
                if (np.all(hdr["_op"] == OP_MESSAGE) and np.all(hdr["_len"] == stride - 9)
                        and np.all(hdr["_channel"] == cid)):
                    rec = np.lib.stride_tricks.as_strided(arr, shape=(n, stride), strides=(stride, 1))
                    self._emit(cid, rec, hdr["_log_time"].astype(np.int64), np.arange(self._count, self._count + n))
                    self._count += n
                    return
        # Any other chunk: walk its records one by one.
        pos = 0
        msgs: list[tuple[int, int, int]] = []
        while pos + 9 <= n_bytes:
            op, ln = struct.unpack_from("<BQ", data, pos)
            if ln > n_bytes - pos - 9:
                if complete:
                    self._problem(f"a record inside {where} claims {ln} bytes, more than the chunk holds; "
                                  f"the rest of the chunk is skipped{self._after(msgs, arr)}")
                break
            if op == OP_MESSAGE:
                if ln >= MIN_MESSAGE_BODY:
                    msgs.append((struct.unpack_from("<H", data, pos + 9)[0], pos, 9 + ln))
                else:
                    self._lose(1, f"a message record inside {where} is shorter than a message header; skipped")
            elif op not in (OP_SCHEMA, OP_CHANNEL):
                # only schemas, channels and messages belong in a chunk: anything else is damage
                self._problem(f"a record of opcode {op:#04x} inside {where}, where only schemas, channels and "
                              f"messages belong; the rest of the chunk is skipped{self._after(msgs, arr)}")
                break
            else:
                if msgs:
                    self._dispatch(arr, msgs)
                    msgs = []
                try:
                    self._definition(op, data[pos + 9 : pos + 9 + ln])
                except MemoryError:
                    raise
                except Exception as exc:
                    self._problem(f"a definition inside a chunk is unreadable ({exc}); skipped")
            pos += 9 + ln
        if msgs:
            self._dispatch(arr, msgs)

    def _after(self, msgs: list[tuple[int, int, int]], arr: np.ndarray) -> str:
        """Where in time the rest of a chunk is lost: after its last message read (``msgs``: the
        messages walked so far, not yet handed on; else the last one handed on)."""
        t = int(_u64s(arr, np.array([msgs[-1][1] + 15]))[0]) if msgs else self._last_time
        return f" (messages after {when(t)})" if t is not None else ""

    def _from_index(self, arr: np.ndarray, mi: dict[int, np.ndarray]) -> bool:
        """Messages located by the chunk's message indexes; False (nothing emitted) if the
        indexes do not match the records."""
        n_bytes = len(arr)
        groups = []
        for cid, entries in mi.items():
            off = entries[:, 1]
            if len(off) == 0:
                continue
            if off.max() > n_bytes - MESSAGE_HEADER_SIZE:
                return False
            off = off.astype(np.int64)
            if len(off) > 1 and np.any(np.diff(off) <= 0):
                off = np.sort(off)
                if np.any(np.diff(off) < MESSAGE_HEADER_SIZE):
                    return False
            d = np.diff(off)
            if len(off) == 1 or np.all(d == d[0]):  # evenly spaced: a strided view of the headers
                hdr = np.ndarray((len(off),), dtype=MESSAGE_HEADER, buffer=arr, offset=int(off[0]),
                                 strides=(int(d[0]) if len(d) else MESSAGE_HEADER_SIZE,))
                op, ch, ln, lt = hdr["_op"], hdr["_channel"], hdr["_len"], hdr["_log_time"]
            else:
                op, ch = arr[off], arr[off + 9].astype(np.int64) | (arr[off + 10].astype(np.int64) << 8)
                ln, lt = _u64s(arr, off + 1), _u64s(arr, off + 15)
            if np.any(op != OP_MESSAGE) or np.any(ch != cid) or np.any(ln > n_bytes):
                return False
            ln = ln.astype(np.int64)
            if np.any(ln < MIN_MESSAGE_BODY) or np.any(off + 9 + ln > n_bytes):
                return False
            groups.append((cid, off, ln, lt.astype(np.int64)))
        if not groups:
            return False
        every = np.concatenate([g[1] for g in groups])
        srt = np.argsort(every, kind="stable")
        if not self._gaps_hold_no_messages(arr, every[srt],
                                           every[srt] + 9 + np.concatenate([g[2] for g in groups])[srt]):
            return False
        rank = np.empty(len(every), np.int64)
        rank[srt] = np.arange(len(every))
        k = 0
        for cid, off, ln, lt in groups:
            order = rank[k : k + len(off)] + self._count
            k += len(off)
            if np.all(ln == ln[0]):
                self._emit(cid, _rows(arr, off, 9 + int(ln[0])), lt, order)
                continue
            for length in np.unique(ln).tolist():
                sel = ln == length
                self._emit(cid, _rows(arr, off[sel], 9 + length), lt[sel], order[sel])
        self._count += len(every)
        return True

    def _gaps_hold_no_messages(self, arr: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> bool:
        """True if the indexed messages (sorted ``starts``, their ``ends``) do not overlap and
        the bytes between them are whole records other than messages (definitions are read):
        the index then accounts for every message of the chunk."""
        gap0 = np.concatenate([[0], ends])
        gap1 = np.concatenate([starts, [len(arr)]])
        if np.any(gap1 < gap0):
            return False
        data = arr.data
        for g in np.flatnonzero(gap1 > gap0).tolist():
            pos, end = int(gap0[g]), int(gap1[g])
            while pos < end:
                if pos + 9 > end:
                    return False
                op, ln = struct.unpack_from("<BQ", data, pos)
                if op == OP_MESSAGE or ln > end - pos - 9:
                    return False
                if op in (OP_SCHEMA, OP_CHANNEL):
                    try:
                        self._definition(op, data[pos + 9 : pos + 9 + ln])
                    except MemoryError:
                        raise
                    except Exception as exc:
                        self._problem(f"a definition inside a chunk is unreadable ({exc}); skipped")
                pos += 9 + ln
        return True

    def _dispatch(self, arr: np.ndarray, msgs: list[tuple[int, int, int]]) -> None:
        m = np.array(msgs, dtype=np.int64)
        order = np.arange(self._count, self._count + len(m))
        self._count += len(m)
        for cid in np.unique(m[:, 0]).tolist():
            in_ch = m[:, 0] == cid
            sel, sel_order = m[in_ch], order[in_ch]
            for length in np.unique(sel[:, 2]).tolist():
                same = sel[:, 2] == length
                rows = sel[same, 1]
                rec = _rows(arr, rows, length)
                lt = _u64s(arr, rows + 15).astype(np.int64)
                self._emit(cid, rec, lt, sel_order[same])

    def _emit(self, cid: int, rec: np.ndarray, lt: np.ndarray, order: np.ndarray) -> None:
        ch = self.channels.get(cid)
        if ch is None and self._summary_start and not self.report.indexed:
            # a file walked record by record (its summary refused) whose footer still points at the
            # summary: its definitions, read now rather than at the data end, declare the channel
            # before later messages come (else its messages would be handed on after them)
            start, self._summary_start = self._summary_start, 0
            self._summary_definitions(start)
            ch = self.channels.get(cid)
        if ch is None:
            if not self.report.indexed and self._held_bytes + rec.nbytes <= MAX_HELD_BYTES:   # the summary may
                # declare it (a file walked record by record)
                self._held.append((cid, rec.copy(), lt.copy(), order.copy()))
                self._held_bytes += rec.nbytes
            else:
                self._undeclare(cid, lt)
            return
        if len(lt):
            last = int(lt.max())
            self._last_time = last if self._last_time is None else max(self._last_time, last)
        self._handed += len(rec)
        self._sink(ch, self.schemas.get(ch.schema_id), rec, lt, order)
