"""Column tables read back by row ranges: in memory, or spilled to raw scratch files.

A long log does not fit in memory once decoded (24 h of 100 Hz IMU samples are 480 MB of doubles,
a smoother's records several GB): the filter keeps such tables on disk, one raw file per column
(native-endian, C order, the rows one after another), and reads the rows it needs, a block at a
time. Reads and writes go through ``os.preadv`` / ``os.pwrite``, not a memory map, so that the
pages read stay in the page cache and out of the process's resident set.

Both kinds of table have the same interface: ``n`` rows, ``append`` (dict of arrays, a row each),
``read(i0, i1)`` (dict of arrays), ``write_at``, ``truncate`` and ``search`` (``np.searchsorted``
on a sorted column, through a sparse index of every ``INDEX_STRIDE``-th value for a spilled one).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

INDEX_STRIDE = 1024


def _columns(spec: dict) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
    """{name: (dtype, row shape)} from {name: dtype or (dtype, shape)}."""
    out = {}
    for name, v in spec.items():
        dtype, shape = (v, ()) if not isinstance(v, tuple) else (v[0], tuple(v[1]))
        out[name] = (np.dtype(dtype), shape)
    return out


class MemoryTable:
    """A column table held in memory (the same interface as ``SpillTable``)."""

    def __init__(self, spec: dict, data: dict[str, np.ndarray] | None = None):
        self.spec = _columns(spec)
        self._parts: dict[str, list[np.ndarray]] = {c: [] for c in self.spec}
        self._whole: dict[str, np.ndarray] | None = None
        self.n = 0
        if data is not None:
            self.append(data)

    def append(self, data: dict[str, np.ndarray]) -> None:
        k = _check(self.spec, data)
        if not k:
            return
        for c, (dtype, _) in self.spec.items():
            self._parts[c].append(np.array(data[c], dtype=dtype, copy=True))
        self._whole = None
        self.n += k

    def _cols(self) -> dict[str, np.ndarray]:
        if self._whole is None:
            self._whole = {c: (np.concatenate(p) if p else np.empty((0, *self.spec[c][1]), self.spec[c][0]))
                           for c, p in self._parts.items()}
            self._parts = {c: [a] for c, a in self._whole.items()}
        return self._whole

    def read(self, i0: int, i1: int, columns=None) -> dict[str, np.ndarray]:
        i0, i1 = max(int(i0), 0), min(int(i1), self.n)
        cols = self._cols()
        return {c: cols[c][i0:max(i1, i0)].copy() for c in (columns or self.spec)}

    def write_at(self, i0: int, data: dict[str, np.ndarray]) -> None:
        """Overwrite (or extend the table by) rows from ``i0``."""
        k = _check(self.spec, data)
        if i0 + k > self.n:
            grow = i0 + k - self.n
            self.append({c: np.zeros((grow, *shape), dtype) for c, (dtype, shape) in self.spec.items()})
        cols = self._cols()
        for c in self.spec:
            cols[c][i0:i0 + k] = data[c]

    def truncate(self) -> None:
        self._parts = {c: [] for c in self.spec}
        self._whole = None
        self.n = 0

    def search(self, column: str, value, side: str = "left") -> int:
        return int(np.searchsorted(self._cols()[column], value, side=side))

    def close(self) -> None:
        self.truncate()


class SpillTable:
    """A column table in raw files ``<folder>/<name>.<column>.bin``, removed by ``close``.

    ``index`` names the columns kept sorted (a time), for ``search``."""

    def __init__(self, folder: str | os.PathLike, name: str, spec: dict, index: tuple[str, ...] = ()):
        self.spec = _columns(spec)
        self.index = tuple(index)
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.paths = {c: folder / f"{name}.{c}.bin" for c in self.spec}
        self._fds = {c: os.open(p, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600) for c, p in self.paths.items()}
        self._row = {c: dtype.itemsize * int(np.prod(shape, dtype=np.int64)) for c, (dtype, shape) in self.spec.items()}
        self._sparse: dict[str, list] = {c: [] for c in self.index}
        self.n = 0

    def append(self, data: dict[str, np.ndarray]) -> None:
        k = _check(self.spec, data)
        if not k:
            return
        for c, (dtype, _) in self.spec.items():
            _write(self._fds[c], np.ascontiguousarray(data[c], dtype=dtype), self.n * self._row[c])
        for c in self._sparse:
            first = (-self.n) % INDEX_STRIDE   # the first row of this batch that falls on the stride
            self._sparse[c].extend(np.asarray(data[c])[first::INDEX_STRIDE].tolist())
        self.n += k

    def write_at(self, i0: int, data: dict[str, np.ndarray]) -> None:
        """Overwrite (or extend the table by) rows from ``i0``; not for the ``index`` columns."""
        k = _check(self.spec, data)
        if self.index:
            raise ValueError("write_at on a table with a sorted index")
        for c, (dtype, _) in self.spec.items():
            _write(self._fds[c], np.ascontiguousarray(data[c], dtype=dtype), int(i0) * self._row[c])
        self.n = max(self.n, int(i0) + k)

    def read(self, i0: int, i1: int, columns=None) -> dict[str, np.ndarray]:
        i0, i1 = max(int(i0), 0), min(int(i1), self.n)
        k = max(i1 - i0, 0)
        out = {}
        for c in columns or self.spec:
            dtype, shape = self.spec[c]
            a = np.empty((k, *shape), dtype=dtype)
            _read(self._fds[c], a, i0 * self._row[c])
            out[c] = a
        return out

    def truncate(self) -> None:
        for fd in self._fds.values():
            os.ftruncate(fd, 0)
        self._sparse = {c: [] for c in self.index}
        self.n = 0

    def search(self, column: str, value, side: str = "left") -> int:
        """``np.searchsorted(column, value, side)`` over the whole (sorted) column."""
        sp = np.asarray(self._sparse[column])
        j = int(np.searchsorted(sp, value, side=side))
        if j == 0:
            return 0
        lo = (j - 1) * INDEX_STRIDE
        block = self.read(lo, min(j * INDEX_STRIDE, self.n), [column])[column]
        return lo + int(np.searchsorted(block, value, side=side))

    def close(self) -> None:
        for c, fd in list(self._fds.items()):
            os.close(fd)
            self.paths[c].unlink(missing_ok=True)
        self._fds = {}

    def __del__(self):
        if getattr(self, "_fds", None):
            self.close()


def _check(spec, data: dict[str, np.ndarray]) -> int:
    missing = [c for c in spec if c not in data]
    if missing:
        raise KeyError(f"columns {missing} missing")
    lens = {len(data[c]) for c in spec}
    if len(lens) != 1:
        raise ValueError("columns of different lengths")
    for c, (_, shape) in spec.items():
        if np.shape(data[c])[1:] != shape:
            raise ValueError(f"column {c}: rows of shape {np.shape(data[c])[1:]}, expected {shape}")
    return lens.pop()


def _write(fd: int, a: np.ndarray, offset: int) -> None:
    view = memoryview(a.reshape(-1)).cast("B")
    done = 0
    while done < len(view):
        done += os.pwrite(fd, view[done:], offset + done)


def _read(fd: int, a: np.ndarray, offset: int) -> None:
    view = memoryview(a.reshape(-1)).cast("B")
    done = 0
    while done < len(view):
        got = os.preadv(fd, [view[done:]], offset + done)
        if got <= 0:
            raise OSError(f"scratch file shorter than expected ({offset + done} bytes)")
        done += got


class Scratch:
    """Where a run keeps its tables: in memory (``folder`` None) or in raw files under ``folder``
    (created if needed; the files are removed by ``close``)."""

    def __init__(self, folder: str | os.PathLike | None = None):
        self.folder = Path(folder) if folder is not None else None
        self._tables: list = []
        self._count = 0

    def table(self, name: str, spec: dict, index: tuple[str, ...] = ()):
        self._count += 1
        if self.folder is None:
            t = MemoryTable(spec)
        else:
            t = SpillTable(self.folder, f"{self._count:03d}-{name}", spec, index)
        self._tables.append(t)
        return t

    def close(self) -> None:
        for t in self._tables:
            t.close()
        self._tables = []

    def __enter__(self) -> Scratch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
