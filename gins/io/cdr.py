"""Batched CDR (XCDR1, little endian) codec for fixed-layout ROS 2 messages.

A ROS 2 message without sequences has a fixed layout once its strings' lengths
are known: every primitive sits at an offset fixed by CDR alignment (each
primitive aligned to its own size, at most 8, counted from the end of the
4-byte encapsulation header). We therefore encode and decode whole batches
with numpy structured views instead of one Python call per message (the
per-message decoders of ``mcap-ros2-support`` cost 25-35 us a message).

Messages in a batch that share their string lengths share a layout; a batch
with mixed string lengths is split into groups, each decoded by one view.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gins.io.ros2_msgs import DEFINITIONS, PRIMITIVES, parse_fields, short_name

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"


@dataclass(frozen=True)
class Prim:
    """A primitive field (or fixed array of them), by dotted path."""

    name: str
    dtype: str
    count: int  # 1 for a scalar
    default: float = 0.0

    @property
    def size(self) -> int:
        return np.dtype(self.dtype).itemsize


@dataclass(frozen=True)
class Str:
    """A string field: uint32 length (with the NUL), bytes, NUL."""

    name: str


Field = Prim | Str


def flatten(type_name: str, definitions: dict[str, str] | None = None) -> tuple[Field, ...]:
    """The primitive fields of a message type, in serialization order."""
    defs = DEFINITIONS if definitions is None else definitions
    return _flatten(short_name(type_name), tuple(sorted(defs.items())))


MAX_NESTING = 32  # nested message types deeper than this are refused (a cycle in a schema read from a file)


@lru_cache(maxsize=256)
def _flatten(type_name: str, defs_items: tuple, depth: int = 0) -> tuple[Field, ...]:
    if depth > MAX_NESTING:
        raise ValueError(f"message type {type_name} nests deeper than {MAX_NESTING} levels")
    defs = dict(defs_items)
    if type_name not in defs:
        raise KeyError(f"no definition for message type {type_name}")
    out: list[Field] = []
    for ftype, name, count, default in parse_fields(defs[type_name], type_name.split("/")[0]):
        if ftype == "string":
            if count is not None:
                raise ValueError(f"string arrays ({name}) have no fixed layout")
            out.append(Str(name))
        elif ftype in PRIMITIVES:
            out.append(Prim(name, PRIMITIVES[ftype], count or 1, default))
        else:
            if count is not None:
                raise ValueError(f"arrays of messages ({name}) are not supported")
            for sub in _flatten(ftype, defs_items, depth + 1):
                if isinstance(sub, Str):
                    out.append(Str(f"{name}.{sub.name}"))
                else:
                    out.append(Prim(f"{name}.{sub.name}", sub.dtype, sub.count, sub.default))
    return tuple(out)


def _align(pos, size: int):
    a = min(size, 8)
    return (pos + a - 1) // a * a


@lru_cache(maxsize=1024)   # once per message type and string sizes, not per chunk (the callers only read it)
def layout(fields: tuple[Field, ...], str_sizes: tuple[int, ...]) -> tuple[dict[str, int], int]:
    """Byte offsets of every field, counted from the start of the payload.

    Parameters
    ----------
    fields : flattened message fields
    str_sizes : encoded byte length of each string, NUL included, in order

    Returns
    -------
    offsets : {field name: offset of the value (for strings: of the length word)}
    size : total payload size in bytes, encapsulation header included
    """
    offsets: dict[str, int] = {}
    pos = 0  # relative to the end of the encapsulation header
    k = 0
    for f in fields:
        if isinstance(f, Str):
            pos = _align(pos, 4)
            offsets[f.name] = 4 + pos
            pos += 4 + str_sizes[k]
            k += 1
        else:
            pos = _align(pos, f.size)
            offsets[f.name] = 4 + pos
            pos += f.size * f.count
    return offsets, 4 + pos


def record_dtype(
    fields: tuple[Field, ...], strings: dict[str, str], prefix: np.dtype | None = None
) -> tuple[np.dtype, dict[str, int]]:
    """A structured dtype holding one encoded message, optionally after a prefix.

    The prefix (for example the header of an MCAP message record) occupies the
    first bytes; the CDR payload follows it.
    """
    encoded = {f.name: strings.get(f.name, "").encode() + b"\x00" for f in fields if isinstance(f, Str)}
    offsets, size = layout(fields, tuple(len(v) for v in encoded.values()))
    base = 0 if prefix is None else prefix.itemsize
    names, formats, offs = [], [], []
    if prefix is not None:
        for name in prefix.names:
            dt, off = prefix.fields[name][:2]
            names.append(name)
            formats.append(dt)
            offs.append(off)
    names.append("_encap")
    formats.append("V4")
    offs.append(base)
    for f in fields:
        if isinstance(f, Str):
            names.append(f.name)
            formats.append("<u4")
            offs.append(base + offsets[f.name])
            names.append(f.name + "._bytes")
            formats.append(f"V{len(encoded[f.name])}")
            offs.append(base + offsets[f.name] + 4)
        else:
            names.append(f.name)
            formats.append((f.dtype, (f.count,)) if f.count > 1 else f.dtype)
            offs.append(base + offsets[f.name])
    dt = np.dtype({"names": names, "formats": formats, "offsets": offs, "itemsize": base + size})
    return dt, {k: v + base for k, v in offsets.items()}


def encode(
    fields: tuple[Field, ...],
    values: dict[str, np.ndarray],
    n: int,
    strings: dict[str, str] | None = None,
    prefix: np.dtype | None = None,
) -> np.ndarray:
    """Encode n messages at once.

    Parameters
    ----------
    fields : flattened message type (``flatten``)
    values : {field name: array of shape (n,) or (n, count)}; fields not given are zero
    n : number of messages
    strings : {string field name: value shared by all n messages}
    prefix : dtype of bytes placed before each payload (left zero)

    Returns
    -------
    Structured array of n records; ``.tobytes()`` is the concatenated messages.
    """
    strings = strings or {}
    dt, _ = record_dtype(fields, strings, prefix)
    out = np.zeros(n, dtype=dt)
    out["_encap"] = np.frombuffer(ENCAPSULATION_CDR_LE, dtype="V4")[0]
    for f in fields:
        if isinstance(f, Str):
            raw = strings.get(f.name, "").encode() + b"\x00"
            out[f.name] = len(raw)
            out[f.name + "._bytes"] = np.frombuffer(raw, dtype=f"V{len(raw)}")[0]
        elif f.name in values:
            out[f.name] = values[f.name]
        elif f.default:
            out[f.name] = f.default
    return out


def _column(rec: np.ndarray, offset: int, dtype, count: int = 1) -> np.ndarray:
    """The values of type ``dtype`` at byte ``offset`` of each row of ``rec`` (n, L), contiguous:
    the rows' bytes viewed as that type first, so the copy moves whole values (6x faster than
    copying the bytes, for 8-byte values in rows of 361 bytes)."""
    dtype = np.dtype(dtype)
    part = rec[:, offset : offset + dtype.itemsize * count]
    try:
        col = np.ascontiguousarray(part.view(dtype))
    except ValueError:   # a layout numpy cannot view as another type: copy the bytes
        col = np.ascontiguousarray(part).view(dtype)
    return col[:, 0] if count == 1 else col


def _gather_u4(rec: np.ndarray, pos: np.ndarray) -> np.ndarray:
    if pos.size and np.all(pos == pos[0]):
        return _column(rec, int(pos[0]), "<u4")
    rows = np.arange(rec.shape[0])[:, None]
    return np.ascontiguousarray(rec[rows, pos[:, None] + np.arange(4)]).view("<u4")[:, 0]


def _string_sizes(rec: np.ndarray, base: int, fields: tuple[Field, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Each row's string sizes (n, n_strings) and whether its layout fits the row (bool (n,)).

    Rows that share the first row's string lengths (the usual case) cost one
    comparison a string; others are walked all at once, vectorized over rows.
    """
    n, width = rec.shape
    n_str = sum(isinstance(f, Str) for f in fields)
    pos, sizes0, uniform = 0, [], True
    for f in fields:
        if isinstance(f, Str):
            pos = _align(pos, 4)
            if base + 4 + pos + 4 > width:
                uniform = False
                break
            words = _column(rec, base + 4 + pos, "<u4")
            if not np.all(words == words[0]):
                uniform = False
                break
            sizes0.append(int(words[0]))
            pos += 4 + sizes0[-1]
        else:
            pos = _align(pos, f.size) + f.size * f.count
    if uniform:
        sizes = np.broadcast_to(np.array(sizes0, dtype=np.int64), (n, n_str))
        return sizes, np.full(n, base + 4 + pos <= width)
    sizes = np.zeros((n, n_str), dtype=np.int64)
    ok = np.ones(n, bool)
    pos = np.zeros(n, dtype=np.int64)
    k = 0
    for f in fields:
        if isinstance(f, Str):
            pos = _align(pos, 4)
            ok &= base + 4 + pos + 4 <= width
            pos = np.where(ok, pos, 0)
            sizes[:, k] = np.where(ok, _gather_u4(rec, base + 4 + pos), 0)
            pos = pos + 4 + sizes[:, k]
            ok &= base + 4 + pos <= width
            pos = np.where(ok, pos, 0)
            k += 1
        else:
            pos = _align(pos, f.size) + f.size * f.count
    return sizes, ok & (base + 4 + pos <= width)


def valid_rows(rec: np.ndarray, base: int, fields: tuple[Field, ...]) -> np.ndarray:
    """Which rows hold a whole little-endian CDR message of this type (bool (n,)).

    A row fails when its encapsulation header is not CDR little endian or its
    string lengths point past its end; ``decode`` needs every row to pass.
    """
    return checked_layout(rec, base, fields)[0]


def checked_layout(rec: np.ndarray, base: int, fields: tuple[Field, ...]) -> tuple[np.ndarray, np.ndarray | None]:
    """(``valid_rows``, the rows' string sizes to hand to ``decode``; None without rows)."""
    n, width = rec.shape
    if n == 0 or width < base + 4:
        return np.zeros(n, bool), None
    enc = (rec[:, base] == ENCAPSULATION_CDR_LE[0]) & (rec[:, base + 1] == ENCAPSULATION_CDR_LE[1])
    sizes, fits = _string_sizes(rec, base, fields)
    return enc & fits, sizes


def decode(
    rec: np.ndarray, base: int, fields: tuple[Field, ...], want: list[str] | None = None,
    sizes: np.ndarray | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Decode a batch of messages given as rows of bytes.

    Parameters
    ----------
    rec : uint8 array (n, L): one message per row (a strided view is fine)
    base : column where each CDR payload starts (its encapsulation header)
    fields : flattened message type
    want : names of the primitive fields to return (default: all)
    sizes : the rows' string sizes from ``checked_layout`` (rows already checked), to skip that walk

    Returns
    -------
    values : {field name: array (n,) or (n, count)}
    strings : {string field name: value of the first message}
    """
    n, width = rec.shape
    prims = {f.name: f for f in fields if isinstance(f, Prim)}
    want = list(prims) if want is None else want
    strs = [f for f in fields if isinstance(f, Str)]
    if n == 0:
        return {w: np.zeros((0,) if prims[w].count == 1 else (0, prims[w].count), prims[w].dtype)
                for w in want}, {}
    if rec[0, base : base + 2].tobytes() != ENCAPSULATION_CDR_LE[:2]:
        raise ValueError("payload is not little-endian CDR")
    if sizes is None:
        sizes, fits = _string_sizes(rec, base, fields)
        if not fits.all():
            raise ValueError("message shorter than its layout")
    out: dict[str, np.ndarray] = {}
    strings: dict[str, str] = {}
    if len(strs) == 0 or np.all(sizes == sizes[0]):
        groups = [(slice(None), tuple(int(s) for s in sizes[0]))]
    else:
        keys, inverse = np.unique(sizes, axis=0, return_inverse=True)
        groups = [(np.flatnonzero(inverse.ravel() == g), tuple(int(s) for s in keys[g]))
                  for g in range(len(keys))]
        for w in want:
            f = prims[w]
            shape = (n,) if f.count == 1 else (n, f.count)
            out[w] = np.empty(shape, dtype=f.dtype)
    for rows, ssz in groups:
        offsets, _ = layout(fields, ssz)
        block = rec if isinstance(rows, slice) else rec[rows]
        for w in want:
            f = prims[w]
            o = base + offsets[w]
            col = _column(block, o, f.dtype, f.count)
            if isinstance(rows, slice):
                out[w] = col
            else:
                out[w][rows] = col
    first_offsets, _ = layout(fields, tuple(int(s) for s in sizes[0]))
    for s, f in zip(sizes[0], strs, strict=True):
        o = base + first_offsets[f.name] + 4
        strings[f.name] = rec[0, o : o + int(s) - 1].tobytes().decode("utf-8", "replace")
    return out, strings
