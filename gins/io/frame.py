"""A stream's rows as numpy columns, with the few DataFrame operations the filter's set-up and its
measurement models use: a long run on a Parquet folder reads, selects and slices its small streams
without pandas (some 0.3 s of a ``gins process``'s start to import) and without a table per window.

``Frame`` answers what a pandas DataFrame answers for those operations, with the same values:
``len``, ``columns``, ``"c" in frame``, ``frame["c"]`` (a ``Column``: a numpy array with
``to_numpy`` and ``iloc``), ``frame[["a", "b"]]``, ``frame[mask]``, ``frame.iloc[rows]`` (a slice
or indices; one row, an int, as a dict), ``frame[["a", "b"]].to_numpy(dtype)`` and
``reset_index(drop=True)``. Columns are never copied by a selection of columns; rows are sliced as
numpy slices them (a view for a slice, a copy for a mask or indices).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


class Column(np.ndarray):
    """One column: a numpy array that also answers ``to_numpy`` and ``iloc`` as a pandas Series."""

    def to_numpy(self, dtype=None) -> np.ndarray:
        """The column as a plain numpy array (a view; converted when ``dtype`` differs)."""
        a = self.view(np.ndarray)
        return a if dtype is None else a.astype(dtype, copy=False)

    @property
    def iloc(self) -> np.ndarray:
        """Positional indexing (the plain array: ``col.iloc[i]`` is ``col[i]``)."""
        return self.view(np.ndarray)


class _ILoc:
    def __init__(self, frame: Frame):
        self._f = frame

    def __getitem__(self, rows):
        if isinstance(rows, (int, np.integer)):
            i = int(rows)
            n = len(self._f)
            if not -n <= i < n:
                raise IndexError(f"row {i} of a frame of {n}")
            return {c: v[i] for c, v in self._f._cols.items()}
        return Frame({c: v[rows] for c, v in self._f._cols.items()}, len_hint=None)


class Frame:
    """Named 1-D numpy columns of one length (see the module docstring)."""

    def __init__(self, cols: Mapping[str, np.ndarray], len_hint: int | None = None):
        self._cols = {str(c): np.asarray(v) for c, v in cols.items()}
        lens = {len(v) for v in self._cols.values()}
        if len(lens) > 1:
            raise ValueError(f"columns of different lengths {sorted(lens)}")
        self._n = lens.pop() if lens else (len_hint or 0)

    @staticmethod
    def concat(parts: list[Frame], columns: list[str] | None = None) -> Frame:
        """The rows of ``parts`` one after the other (``columns``: those of an empty result)."""
        if not parts:
            return Frame({c: np.zeros(0, np.int64 if c == "t" else np.float64) for c in (columns or ["t"])})
        if len(parts) == 1:
            return parts[0]
        return Frame({c: np.concatenate([p._cols[c] for p in parts]) for c in parts[0].columns})

    @property
    def columns(self) -> list[str]:
        return list(self._cols)

    def __len__(self) -> int:
        return self._n

    def __contains__(self, column: str) -> bool:
        return column in self._cols

    def __getitem__(self, key):
        if isinstance(key, str):
            return self._cols[key].view(Column)
        if isinstance(key, list):
            return Frame({c: self._cols[c] for c in key}, len_hint=self._n)
        mask = np.asarray(key)
        if mask.dtype != np.bool_ or mask.shape != (self._n,):
            raise TypeError("a frame is indexed by a column name, a list of names or a boolean mask of its rows")
        return Frame({c: v[mask] for c, v in self._cols.items()})

    @property
    def iloc(self) -> _ILoc:
        return _ILoc(self)

    def to_numpy(self, dtype=None) -> np.ndarray:
        """The columns side by side (rows, columns), as ``DataFrame.to_numpy`` makes them: in
        Fortran order (a DataFrame's block holds a column per row), so that what numpy computes
        from it takes the same loops (a transcendental ufunc on contiguous data may take a SIMD loop
        whose last bit differs from the strided one's; a matrix product, another BLAS kernel)."""
        if not self._cols:
            return np.zeros((self._n, 0), dtype=dtype or np.float64)
        out = np.stack(list(self._cols.values()), axis=0).T
        return out if dtype is None else out.astype(dtype, order="K", copy=False)

    def reset_index(self, drop: bool = True) -> Frame:
        """The frame itself (its rows have no index to reset)."""
        if not drop:
            raise ValueError("a Frame has no index to keep")
        return self

    def items(self):
        return self._cols.items()

    def to_pandas(self):
        """The rows as a pandas DataFrame (the columns copied)."""
        import pandas as pd

        return pd.DataFrame({c: v.copy() for c, v in self._cols.items()})
