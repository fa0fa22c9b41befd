"""Recovering what a damaged MCAP file still holds when it is walked record by record.

A record whose length points past the end of the file is resynchronized on: the walk goes on
at the next plausible chunk (header consistent, decompresses, CRC), and what lies between is
said (bytes, and the messages of a damaged chunk, counted by its message indexes when they are
found); a chunk cut by the end of the file gives its decodable prefix. Every scan is bounded by
the file's size (a budget of bytes read), so a file crafted with a fake chunk header every few
bytes cannot make it quadratic.

``Resync`` is a part of ``gins.io.mcap_file.McapReader`` (its file, chunk decoding, and the
record of what was lost are the reader's), kept apart from the fast paths of intact files.
"""

from __future__ import annotations

import io
import struct

import numpy as np

from gins.io.mcap_format import (
    MAX_CHUNK_BYTES,
    MAX_COMPRESSION_RATIO,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    _Damaged,
    _max_chunk_record,
    _u64s,
    crc32,
    when,
)

_FRAME_MAGIC = {3: (b"lz4", b"\x04\x22\x4d\x18"), 4: (b"zstd", b"\x28\xb5\x2f\xfd")}


def _chunk_header_fits(arr: np.ndarray, cand: np.ndarray, room: np.ndarray) -> np.ndarray:
    """Which chunk-opcode positions ``cand`` in ``arr`` start a self-consistent chunk header: times in
    order, at most ``MAX_CHUNK_BYTES`` uncompressed, a record of 40 bytes + name + compressed size
    within ``room``, and per compression: none with equal sizes, lz4/zstd named so, with their frame
    magic and a ratio within ``MAX_COMPRESSION_RATIO``."""
    ln, t0, t1, usize = (_u64s(arr, cand + k) for k in (1, 9, 17, 25))
    name = (_u64s(arr, cand + 37) & 0xFFFFFFFF).astype(np.int64)
    ok = (t0 <= t1) & (usize <= MAX_CHUNK_BYTES) & (ln <= room)
    csize0 = _u64s(arr, cand + 41)
    fits = ok & (name == 0) & (ln == csize0 + np.uint64(40)) & (usize == csize0)
    for n, (label, magic) in _FRAME_MAGIC.items():
        csize = _u64s(arr, cand + 41 + n)
        named = np.ones(len(cand), bool)
        for k, b in enumerate(label):
            named &= arr[cand + 41 + k] == b
        for k, b in enumerate(magic):
            named &= arr[cand + 49 + n + k] == b
        ratio = (usize <= np.uint64(MAX_COMPRESSION_RATIO) * np.maximum(csize, np.uint64(1))) | \
            (usize <= np.uint64(1 << 20))
        fits |= ok & (name == n) & (ln == csize + np.uint64(40 + n)) & named & ratio
    return fits


class Resync:
    """The recovery half of ``McapReader`` (which it is mixed into): resynchronizing past a
    damaged length, counting what it cost, salvaging a cut chunk."""

    def _resync(self, start: int) -> int | None:
        """Byte position of the first plausible chunk record at or after ``start``, or None: opcode
        0x06, a header whose lengths agree (record = 40 bytes + name + compressed size, a known
        compression, times in order, at most ``MAX_CHUNK_BYTES`` uncompressed) and a payload that
        decompresses to its size and passes its CRC. The file is scanned 4 MiB at a time, once,
        and the candidates that pass the header's checks (for an uncompressed one, its sizes agree;
        for zstd or lz4, the payload starts with that format's frame magic and the ratio is within
        ``MAX_COMPRESSION_RATIO``) are read within a budget of twice the file's size, so that a
        file crafted with a fake chunk header every few bytes cannot make the scan quadratic."""
        f, size = self._f, self._f.size
        step, head = 1 << 22, 9 + 40 + 4 + 4   # record and chunk headers (a name of up to 4 bytes), a magic
        budget = getattr(self, "_resync_budget", 2 * size + (64 << 20))
        pos = start
        while pos + head <= size:
            arr = np.frombuffer(f.read(pos, step + head), np.uint8)
            lim = min(step, len(arr) - head + 1)
            cand = np.flatnonzero(arr[:lim] == OP_CHUNK)
            if len(cand):
                fits = _chunk_header_fits(arr, cand, np.uint64(size - 9) - (pos + cand).astype(np.uint64))
                for c in cand[fits].tolist():
                    budget -= int(_u64s(arr, np.array([c + 1]))[0])
                    if budget < 0:
                        self._resync_budget = 0
                        return None
                    if self._plausible_chunk(pos + c):
                        self._resync_budget = budget
                        return pos + c
            pos += lim
        self._resync_budget = budget
        return None

    def _plausible_chunk(self, pos: int) -> bool:
        """True if the record at ``pos`` is a chunk that decompresses and passes its CRC (a chunk
        without a CRC: whose records fill it exactly)."""
        try:
            op, body = self._record(pos, _max_chunk_record())
            start, end, usize, ucrc, comp, csize, d0 = self._chunk_header(body, 0, len(body))
            if op != OP_CHUNK or comp not in ("", "zstd", "lz4") or d0 + csize != len(body):
                return False
            data = self._decompress(comp, body, d0, d0 + csize, usize, f"the chunk at byte {pos} (")
        except _Damaged:
            return False
        if ucrc:
            return crc32(data) == ucrc
        p = 0
        while p + 9 <= len(data):
            rop, rln = struct.unpack_from("<BQ", data, p)
            if rop not in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                return False
            p += 9 + rln
        return p == len(data)

    def _skip(self, pos: int, op: int, ln: int, q: int) -> None:
        """Say what was lost between a record whose length is damaged (at ``pos``) and the next
        plausible chunk (at ``q``): the bytes, and the messages of a damaged chunk: one whose
        header still fits before ``q`` is read as a chunk (CRC checked), else its decodable
        prefix; its message indexes, if found, count what was lost."""
        before, lost_before, t_before = self._count, self.report.messages_lost, self._last_time
        if op == OP_CHUNK:
            self._damaged_chunk(pos, q)
            self._chunk_done()
        got, dropped = self._count - before, self.report.messages_lost - lost_before
        indexed = self._indexed_before(pos + 9, q) if op == OP_CHUNK else None
        self.report.bytes_lost += q - pos
        what = (f"the record at byte {pos} (opcode 0x{op:02x}) claims {ln} bytes, more than the file holds: "
                f"its length is damaged; bytes {pos} to {q} ({q - pos} bytes) skipped to the next chunk"
                f"{self._between(t_before, q)}")
        if op != OP_CHUNK:
            self._problem(f"{what}; no chunk lost")
        elif indexed is not None:
            lost = max(indexed - got - dropped, 0)
            self._lose(lost, f"{what}; of the damaged chunk's {indexed} messages {got} read, "
                             f"{indexed - got} lost")
        else:
            self._chunks_lost += 1
            self._problem(f"{what}; of the damaged chunk {got} messages read, an unknown number lost")

    def _between(self, t_before: int | None, q: int) -> str:
        """The time span of a damaged region, from its neighbours: the last message read before it
        (``t_before``) and the start time in the header of the chunk at byte ``q`` after it."""
        t_next = struct.unpack("<Q", self._f.read(q + 9, 8))[0]
        if t_before is None:
            return f" (messages before {when(t_next)})"
        return f" (messages between {when(t_before)} and {when(t_next)})"

    def _damaged_chunk(self, pos: int, q: int) -> None:
        """The messages of the chunk at ``pos`` whose record length is damaged, the next chunk at ``q``."""
        body = self._f.read(pos + 9, min(q - pos - 9, _max_chunk_record()))
        try:
            *_, csize, d0 = self._chunk_header(body, 0, len(body))
        except _Damaged:
            return
        if d0 + csize > len(body):   # its sizes are damaged too: what decompresses
            self._salvage_chunk(pos + 9, q)
            return
        try:
            self._chunk(body, pos, 0, d0 + csize, None)
        except _Damaged as exc:
            self._problem(f"{exc}; its messages lost")

    def _indexed_before(self, lo: int, q: int) -> int | None:
        """Messages counted by a run of message index records ending at byte ``q`` and starting
        after ``lo`` (those of a damaged chunk), or None if there is none."""
        if q - lo > 2 * _max_chunk_record():
            return None
        buf = self._f.read(lo, q - lo)
        end = len(buf)
        # from the last candidate back, each parsed once: the messages of the run from it to ``end``
        # (None: it does not reach ``end``), so that a run of many index records that falls short
        # of the end is not walked again from each of its records (quadratic)
        run: dict[int, int | None] = {end: 0}
        first = None
        for p in np.flatnonzero(np.frombuffer(buf, np.uint8) == OP_MESSAGE_INDEX)[::-1].tolist():
            run[p] = None
            if p + 15 > end:
                continue
            rln = struct.unpack_from("<Q", buf, p + 1)[0]
            got = self._parse_mi(buf, p + 9, p + 9 + rln) if rln <= end - p - 9 else None
            if got is not None and 15 + len(got[1]) * 16 == 9 + rln and run.get(p + 9 + rln) is not None:
                run[p] = len(got[1]) + run[p + 9 + rln]
                first = p
        return None if first is None else run[first]

    def _salvage_chunk(self, b0: int, end: int) -> None:
        """Messages from the decodable prefix of a chunk whose body starts at byte ``b0`` and is
        cut at byte ``end`` (the end of the file, or the next chunk)."""
        buf = self._f.read(b0, min(end - b0, _max_chunk_record()))
        size = len(buf)
        try:
            start, end_t, usize, ucrc, comp, _, d0 = self._chunk_header(buf, 0, size)
        except _Damaged:
            return
        limit = min(usize, MAX_CHUNK_BYTES)
        data = b""
        try:
            if comp == "":
                data = buf[d0 : d0 + limit]
            elif comp == "zstd":
                import zstandard

                r = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(buf[d0:size]), read_across_frames=False)
                parts, got = [], 0
                try:
                    while got < limit:
                        piece = r.read(min(1 << 20, limit - got))
                        if not piece:
                            break
                        parts.append(piece)
                        got += len(piece)
                except zstandard.ZstdError:
                    pass
                data = b"".join(parts)
            elif comp == "lz4":
                import lz4.frame

                data = lz4.frame.LZ4FrameDecompressor().decompress(buf[d0:size], max_length=limit)
        except MemoryError:
            raise
        except Exception:
            data = b""
        where = f"the chunk at byte {b0 - 9} ({when(start)} to {when(end_t)})"
        if len(data) == usize and self._dropped_by_crc(data, ucrc, 0, where):   # whole after all
            return
        if data:   # a prefix (cut) cannot be checked: a CRC covers the whole chunk
            self._walk_chunk(data, None, complete=len(data) == usize, where=where)
