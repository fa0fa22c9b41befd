"""Logs <-> Parquet folders: one ``<stream>.parquet`` per stream (zstd).

Units, frame and provenance go into each file's Arrow schema metadata under the
key ``gins`` (JSON): ``{"stream": .., "units": {..}, "meta": {..}, "log": {..}}``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gins.errors import InputError
from gins.io.frame import Frame
from gins.io.streams import TIME, Log, safe_stream_name, stream_units

if TYPE_CHECKING:   # pandas is imported where a DataFrame is made: ``column_batches`` reads without it
    import pandas as pd

META_KEY = b"gins"

# pyarrow's conversions to and from numpy (``pa.array``, ``Array.to_numpy``) import pandas when it is
# installed (some 0.3 s); fixed-width numbers go through their buffers instead (the same values)
_NUMERIC = {pa.int8(): np.int8, pa.int16(): np.int16, pa.int32(): np.int32, pa.int64(): np.int64,
            pa.uint8(): np.uint8, pa.uint16(): np.uint16, pa.uint32(): np.uint32, pa.uint64(): np.uint64,
            pa.float32(): np.float32, pa.float64(): np.float64}


def to_arrow(values) -> pa.Array:
    """A 1-D numpy array as an Arrow array: ``pa.array(values)``'s (NaN a value, not a null),
    without pyarrow's conversion for fixed-width numbers (see ``_NUMERIC``)."""
    a = np.asarray(values)
    if a.ndim == 1 and a.dtype.kind in "iuf" and a.dtype.isnative and a.dtype.itemsize in (1, 2, 4, 8):
        a = np.ascontiguousarray(a)
        return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), [None, pa.py_buffer(a)])
    return pa.array(a)


def to_numpy(column: pa.ChunkedArray) -> np.ndarray | None:
    """A fixed-width numeric Arrow column as numpy, as ``to_pandas`` makes it (a null of a float
    column NaN), read from its buffers (read-only when not copied); None for any other type and for
    an integer column with nulls (pandas makes it float)."""
    dt = _NUMERIC.get(column.type)
    if dt is None:
        return None
    parts = []
    for ch in column.chunks:
        validity, data = ch.buffers()[:2]
        a = np.frombuffer(data, dtype=dt, count=len(ch), offset=ch.offset * np.dtype(dt).itemsize) if len(ch) \
            else np.zeros(0, dt)
        if ch.null_count:
            if np.dtype(dt).kind != "f":
                return None
            bits = np.unpackbits(np.frombuffer(validity, np.uint8), bitorder="little")
            a = a.copy()
            a[~bits[ch.offset:ch.offset + len(ch)].astype(bool)] = np.nan
        parts.append(a)
    if not parts:
        return np.zeros(0, dt)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def write_stream(path: str | os.PathLike, name: str, df, meta: dict | None = None,
                 log_meta: dict | None = None) -> None:
    """Write one stream table to a Parquet file (not atomic by itself)."""
    table = pa.Table.from_arrays([to_arrow(df[c].to_numpy()) for c in df.columns], names=list(df.columns))
    info = {"stream": name, "units": stream_units(name, df.columns, meta), "meta": meta or {},
            "log": log_meta or {}}
    table = table.replace_schema_metadata({META_KEY: json.dumps(info).encode()})
    pq.write_table(table, path, compression="zstd", use_dictionary=False, write_statistics=True)


ROW_GROUP_ROWS = 1 << 16


class StreamWriter:
    """One stream written to a Parquet file a chunk at a time, as a long run makes it; its gins
    metadata, which may depend on the whole stream, goes into the file at ``close``.

    The file holds what ``write_stream`` writes (same columns, types and metadata, zstd), in row
    groups of ``ROW_GROUP_ROWS`` rows (the chunks are held until they make one: the writer keeps
    about 40 kB of metadata per row group of 47 columns until it closes, 850 bytes a column chunk,
    so that small row groups would grow with the log); complete only once closed (not atomic).

    A row group is encoded, compressed and written by a thread of its own while the caller makes
    the next (pyarrow lets go of the GIL there, and the filter's kernel does too): one row group in
    flight at a time, its error raised by the next ``write`` or by ``close``."""

    def __init__(self, path: str | os.PathLike, **meta: str):
        self.path = Path(path)
        self.meta = dict(meta)
        self.columns: list[str] | None = None
        self._w: pq.ParquetWriter | None = None
        self._held: list[pa.Table] = []
        self._pool = None       # the writing thread (a ThreadPoolExecutor of one), made at the first row group
        self._pending = None    # the row group being written (a Future)

    def write(self, df) -> None:
        """Add a chunk of rows: a DataFrame, or a mapping of column name to 1-D array (written as
        they are, with no table in between)."""
        if isinstance(df, dict):
            arrays = {c: np.asarray(v) for c, v in df.items()}
        else:   # a DataFrame or a Frame
            arrays = {c: np.asarray(df[c].to_numpy()) for c in df.columns}
        table = pa.Table.from_arrays([to_arrow(v) for v in arrays.values()], names=list(arrays))
        if self._w is None:
            self.columns = list(arrays)
            # without the Arrow schema in the file, its key-value metadata (added at close) is the
            # schema's metadata to readers; the column types are the Parquet ones (int64, double, int8)
            self._w = pq.ParquetWriter(self.path, table.schema, compression="zstd", use_dictionary=False,
                                       write_statistics=True, store_schema=False)
        self._held.append(table)
        if sum(len(t) for t in self._held) >= ROW_GROUP_ROWS:
            self._flush()

    def _flush(self) -> None:
        if self._held:
            rows = pa.concat_tables(self._held)   # the chunks as they are, one row group
            self._held = []
            self._wait()
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._pool = ThreadPoolExecutor(1, thread_name_prefix="gins-parquet")
            # in a list the writing thread empties: the executor keeps a task's arguments until it
            # returns, and the table must be gone before its memory is given back
            self._pending = self._pool.submit(self._write_group, [rows])
            del rows

    def _write_group(self, box: list) -> None:
        """One row group (``box``'s one table) into the file (the writing thread), then the memory
        its making freed given back (``gins.io.memory``: a long run's resident set does not creep)."""
        from gins.io.memory import release_free_memory

        rows = box.pop()
        self._w.write_table(rows, row_group_size=len(rows))
        del rows
        release_free_memory()

    def _wait(self) -> None:
        """Wait for the row group in flight; its error, if any, raised here."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()

    def _stop(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def close(self, name: str, log_meta: dict | None = None) -> None:
        """Finish the file as stream ``name`` with the log's metadata ``log_meta``."""
        info = {"stream": name, "units": stream_units(name, self.columns or [], self.meta), "meta": self.meta,
                "log": log_meta or {}}
        kv = {META_KEY.decode(): json.dumps(info)}
        try:
            self._flush()
            self._wait()
        finally:
            self._stop()
        if hasattr(self._w, "add_key_value_metadata"):
            self._w.add_key_value_metadata(kv)
            self._w.close()
            return
        # an older pyarrow: copy the row groups into a file opened with the metadata
        self._w.close()
        body = self.path.with_name(self.path.name + ".body")
        os.replace(self.path, body)
        src = pq.ParquetFile(body)
        with pq.ParquetWriter(self.path, src.schema_arrow.with_metadata(kv), compression="zstd", use_dictionary=False,
                              write_statistics=True, store_schema=False) as w:
            for i in range(src.num_row_groups):
                w.write_table(src.read_row_group(i))
        body.unlink()

    def abort(self) -> None:
        self._held = []
        try:
            self._wait()
        except Exception:   # the file is thrown away: the error raised is the run's own
            pass
        finally:
            self._stop()
        if self._w is not None:
            self._w.close()
        self.path.unlink(missing_ok=True)


def write_parquet_dir(log: Log, folder: str | os.PathLike) -> None:
    """Write every stream of a log into ``folder`` (which must exist)."""
    for name, df in log.streams.items():
        write_stream(stream_file(folder, name), name, df, log.stream_meta.get(name), log.meta)


def stream_file(folder: str | os.PathLike, name: str) -> Path:
    """The file of stream ``name`` in an output folder: ``<name>.parquet``, never outside it."""
    folder = Path(folder)
    target = folder / f"{name}.parquet"
    if target.resolve().parent != folder.resolve():  # names are checked by Log.add; never trust
        raise InputError(f"stream name {name!r} would leave the output folder")
    return target


def _str_dict(d) -> dict[str, str]:
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in d.items()} if isinstance(d, dict) else {}


def read_stream(path: str | os.PathLike):
    """Read one stream file: (name, DataFrame, stream meta, log meta); see ``read_stream_checked``."""
    return read_stream_checked(path)[:4]


def _stream_info(path: Path, metadata) -> tuple[str, dict, list[str]]:
    """(stream name, gins metadata, problems) of a stream file from its schema metadata."""
    problems = []
    raw = (metadata or {}).get(META_KEY)
    info = {}
    if raw:
        try:
            info = json.loads(raw)
        except ValueError:
            info = None
        if not isinstance(info, dict):
            problems.append(f"{path}: the gins metadata is not a JSON object; ignored")
            info = {}
    stem = info.get("stream") if isinstance(info.get("stream"), str) else path.stem
    return safe_stream_name(stem), info, problems


def _check_columns(path: Path, names: list[str]) -> None:
    if TIME not in names:
        raise InputError(f"{path}: stream table has no 't' column")
    if len(set(names)) != len(names):
        raise InputError(f"{path}: column names repeat")


def _check_times(path: Path, table: pa.Table) -> None:
    for col in (TIME, "t_log"):
        if col in table.column_names and table.column(col).null_count:
            raise InputError(f"{path}: column {col!r} has {table.column(col).null_count} missing values")


def _frame(path: Path, table: pa.Table) -> pd.DataFrame:
    """The table as a DataFrame with int64 ns times; an error for nulls or other types there."""
    import pandas as pd

    _check_times(path, table)
    try:
        df = table.to_pandas()
    except (pa.ArrowException, ValueError, TypeError) as exc:
        raise InputError(f"{path}: columns of types gins cannot read ({exc})") from None
    for col in (TIME, "t_log"):
        if col not in df.columns or df[col].dtype == np.int64:
            continue
        kind = df[col].dtype
        if isinstance(kind, pd.DatetimeTZDtype) or np.issubdtype(np.asarray(df[col]).dtype, np.datetime64):
            df[col] = pd.to_datetime(df[col], utc=True).dt.tz_localize(None).astype("datetime64[ns]").astype(np.int64)
        else:
            raise InputError(f"{path}: column {col!r} must be int64 nanoseconds, found {kind}")
    return df


def read_stream_checked(path: str | os.PathLike):
    """Read one stream file: (name, DataFrame, stream meta, log meta, problems).

    Refused with an ``InputError`` naming the file: not Parquet, no ``t`` column,
    ``t`` not int64 nanoseconds (or a timestamp type), nulls in ``t``.
    """
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable Parquet file ({str(exc).splitlines()[0][:200]})") from None
    name, info, problems = _stream_info(path, table.schema.metadata)
    _check_columns(path, table.column_names)
    df = _frame(path, table)
    return name, df, _str_dict(info.get("meta", {})), _str_dict(info.get("log", {})), problems


BATCH_ROWS = 1 << 16


class StreamReader:
    """One stream file read a batch of rows at a time, with ``read_stream_checked``'s checks and
    conversions: a long log's streams are never whole in memory.

    Attributes: ``name``, ``meta`` and ``log_meta`` (str -> str), ``problems``, ``columns``, ``rows``."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            with pq.ParquetFile(self.path) as f:
                schema = f.schema_arrow
                self.rows = int(f.metadata.num_rows)
                self.nulls_known = _null_free(f, schema)
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise InputError(f"{self.path}: not a readable Parquet file ({str(exc).splitlines()[0][:200]})") from None
        self.name, info, self.problems = _stream_info(self.path, schema.metadata)
        self.columns = list(schema.names)
        _check_columns(self.path, self.columns)
        self.meta = _str_dict(info.get("meta", {}))
        self.log_meta = _str_dict(info.get("log", {}))
        self.schema = schema

    def sample(self) -> pd.DataFrame:
        """The stream with no rows: its columns (in file order) and their types as read."""
        return _frame(self.path, self.schema.empty_table())

    def batches(self, columns=None, rows: int | None = None):
        """DataFrames of ``rows`` rows (default ``BATCH_ROWS``; the last fewer) with ``t`` and the
        ``columns`` present (all: None)."""
        for table, want in self._tables(columns, rows):
            df = _frame(self.path, table)
            yield df[want] if table.num_columns > len(want) else df
        pa.default_memory_pool().release_unused()

    def column_batches(self, columns=None, rows: int | None = None):
        """``batches`` as ``Frame``s of numpy columns, without pandas: the same values (numeric
        columns as ``to_pandas`` makes them: nulls NaN; a table with any other type, or times
        not int64, goes through ``batches``' DataFrame)."""
        for table, want in self._tables(columns, rows):
            yield _columns(self.path, table, want)

    def _tables(self, columns, rows: int | None):
        """Arrow tables of ``rows`` rows (default ``BATCH_ROWS``) of ``t``, the ``columns``
        present (all: None) and ``t_log`` when the file has it (the stamp's check needs it), each
        with the names asked for (``want``)."""
        rows = rows or BATCH_ROWS
        want = [TIME] + [c for c in (self.columns if columns is None else columns) if c != TIME and c in self.columns]
        read = want + (["t_log"] if "t_log" in self.columns and "t_log" not in want else [])
        try:
            # not pre-buffered: a pre-buffering reader keeps every row group's bytes it has read
            with pq.ParquetFile(self.path, pre_buffer=False) as f:
                for batch in f.iter_batches(batch_size=rows, columns=read, use_threads=False):
                    yield pa.Table.from_batches([batch]), want
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise InputError(f"{self.path}: not a readable Parquet file ({str(exc).splitlines()[0][:200]})") from None
        pa.default_memory_pool().release_unused()


def _columns(path: Path, table: pa.Table, want: list[str]) -> Frame:
    """The columns ``want`` of an Arrow table as a ``Frame`` (``_frame``'s checks and values)."""
    _check_times(path, table)
    times = [c for c in (TIME, "t_log") if c in table.column_names]
    if all(table.schema.field(c).type == pa.int64() for c in times):
        cols = {c: to_numpy(table.column(c)) for c in want}
        if all(v is not None for v in cols.values()):
            return Frame(cols, len_hint=table.num_rows)
    df = _frame(path, table)
    return Frame({c: df[c].to_numpy() for c in want}, len_hint=len(df))


def _null_free(f: pq.ParquetFile, schema: pa.Schema) -> bool:
    """Whether the row-group statistics show no missing value in the columns whose type as read
    would depend on them (integers and booleans become floats and objects with one; ``t`` and
    ``t_log`` refuse them): a file whose batches all read as the whole file does."""
    cols = [i for i, fld in enumerate(schema) if fld.name in (TIME, "t_log") or pa.types.is_integer(fld.type)
            or pa.types.is_boolean(fld.type)]
    md = f.metadata
    if md.num_columns != len(schema):
        return False
    for g in range(md.num_row_groups):
        rg = md.row_group(g)
        if not rg.num_rows:
            continue
        for i in cols:
            st = rg.column(i).statistics
            if st is None or not st.has_null_count or st.null_count:
                return False
    return True


def stream_readers(folder: str | os.PathLike) -> tuple[dict[str, StreamReader], dict[str, str], list[str]]:
    """The stream files of a Parquet folder (or one file), as ``read_parquet_dir`` takes them,
    without reading their rows: ({name: reader}, log meta, problems)."""
    folder = Path(folder)
    files = [folder] if folder.is_file() else sorted(folder.glob("*.parquet"))
    if not files:
        raise InputError(f"{folder}: no <stream>.parquet files in this folder")
    readers: dict[str, StreamReader] = {}
    meta: dict[str, str] = {}
    problems: list[str] = []
    for f in files:
        r = StreamReader(f)
        problems.extend(r.problems)
        if r.name in readers:
            problems.append(f"{f}: stream {r.name!r} already read from another file; skipped")
            continue
        readers[r.name] = r
        meta.update(r.log_meta)
    return readers, meta, problems


def read_parquet_dir(folder: str | os.PathLike, streams: list[str] | None = None) -> Log:
    """Read a folder of ``<stream>.parquet`` files (or a single such file) into a Log."""
    folder = Path(folder)
    files = [folder] if folder.is_file() else sorted(folder.glob("*.parquet"))
    if not files:
        raise InputError(f"{folder}: no <stream>.parquet files in this folder")
    log = Log(source=str(folder))
    for f in files:
        if streams is not None and f.stem not in streams:
            continue
        name, df, meta, log_meta, problems = read_stream_checked(f)
        log.problems.extend(problems)
        if name in log.streams:
            log.problems.append(f"{f}: stream {name!r} already read from another file; skipped")
            continue
        log.add(name, df, **meta)
        log.meta.update(log_meta)
    return log
