"""The MCAP container (format version 0) as gins writes and reads it: what the writer
(``gins.io.mcap_write``) and the reader (``gins.io.mcap_file``) share.

Magic, opcodes, the message record header as a numpy dtype (a message travels as a row: the
31-byte header, then the payload), the caps every length read from a file is held to, and the
record primitives: every record other than chunks and message indexes is serialized and parsed
by the official ``mcap`` package's record classes, each on the bounded bytes of one record.
"""

from __future__ import annotations

import datetime as dt
import io

import numpy as np
from mcap import records as mr
from mcap.data_stream import ReadDataStream, RecordBuilder

try:  # ISA-L's CRC-32 (SIMD): the checksum of zlib.crc32, 7x faster here (the reader checks every byte)
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover
    from zlib import crc32  # noqa: F401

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
MIN_MESSAGE_BODY = 22  # channel id, sequence, log time, publish time

#: Largest decompressed chunk gins accepts [bytes]. Writers use about 1 MiB (gins, the
#: ``mcap`` libraries) to 4 MiB (rosbag2); a larger claim is taken as damage.
MAX_CHUNK_BYTES = 256 * 1024 * 1024
#: Most bytes of messages of undeclared channels held until the summary is read [bytes]
MAX_HELD_BYTES = 64 * 1024 * 1024
MAX_COMPRESSION_RATIO = 1000   # uncompressed / compressed of a chunk; real logs reach tens

_FOOTER_SIZE = 9 + 20
_DATA_END_SIZE = 9 + 4


class McapFormatError(ValueError):
    """The bytes are not a readable MCAP file."""


class _Damaged(Exception):
    """One record is unreadable (the walk goes on past it)."""


def _serialize(*records: mr.McapRecord) -> bytes:
    b = RecordBuilder()
    for r in records:
        r.write(b)
    return b.end()


def _parse(cls, body) -> mr.McapRecord:
    """An official record class parsing the bounded bytes of one record body."""
    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def when(ns: int) -> str:
    """ISO time (UTC, ms) of a log time [ns], for messages."""
    try:
        return dt.datetime.fromtimestamp(ns / 1e9, dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
    except (OverflowError, OSError, ValueError):
        return f"{ns} ns"


def _u64s(arr: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at each byte position of a uint8 array (positions checked by the caller)."""
    return np.ascontiguousarray(arr[pos[:, None] + np.arange(8)]).view("<u8")[:, 0]


def _max_chunk_record() -> int:
    """Largest chunk record gins reads [bytes]: a header and at most ``MAX_CHUNK_BYTES`` compressed
    (zstd and lz4 grow incompressible data by well under 1/64)."""
    return MAX_CHUNK_BYTES + MAX_CHUNK_BYTES // 64 + 4096
