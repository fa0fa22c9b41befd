"""Logs <-> Parquet folders: one ``<stream>.parquet`` per stream (zstd).

Units, frame and provenance go into each file's Arrow schema metadata under the
key ``gins`` (JSON): ``{"stream": .., "units": {..}, "meta": {..}, "log": {..}}``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from gins.errors import InputError
from gins.io.streams import TIME, Log, safe_stream_name, stream_units

META_KEY = b"gins"


def write_stream(path: str | os.PathLike, name: str, df, meta: dict | None = None,
                 log_meta: dict | None = None) -> None:
    """Write one stream table to a Parquet file (not atomic by itself)."""
    arrays = {c: pa.array(np.asarray(df[c].to_numpy())) for c in df.columns}
    table = pa.table(arrays)
    info = {"stream": name, "units": stream_units(name, df.columns, meta), "meta": meta or {},
            "log": log_meta or {}}
    table = table.replace_schema_metadata({META_KEY: json.dumps(info).encode()})
    pq.write_table(table, path, compression="zstd", use_dictionary=False, write_statistics=True)


def write_parquet_dir(log: Log, folder: str | os.PathLike) -> None:
    """Write every stream of a log into ``folder`` (which must exist)."""
    folder = Path(folder)
    for name, df in log.streams.items():
        target = folder / f"{name}.parquet"
        if target.resolve().parent != folder.resolve():  # names are checked by Log.add; never trust
            raise InputError(f"stream name {name!r} would leave the output folder")
        write_stream(target, name, df, log.stream_meta.get(name), log.meta)


def _str_dict(d) -> dict[str, str]:
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in d.items()} if isinstance(d, dict) else {}


def read_stream(path: str | os.PathLike):
    """Read one stream file: (name, DataFrame, stream meta, log meta); see ``read_stream_checked``."""
    return read_stream_checked(path)[:4]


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
    problems = []
    raw = (table.schema.metadata or {}).get(META_KEY)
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
    name = safe_stream_name(stem)
    if TIME not in table.column_names:
        raise InputError(f"{path}: stream table has no 't' column")
    if len(set(table.column_names)) != len(table.column_names):
        raise InputError(f"{path}: column names repeat")
    for col in (TIME, "t_log"):
        if col in table.column_names and table.column(col).null_count:
            raise InputError(f"{path}: column {col!r} has {table.column(col).null_count} missing values")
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
    return name, df, _str_dict(info.get("meta", {})), _str_dict(info.get("log", {})), problems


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
