"""Logs <-> Parquet folders: one ``<stream>.parquet`` per stream (zstd).

Units, frame and provenance go into each file's Arrow schema metadata under the
key ``gins`` (JSON): ``{"stream": .., "units": {..}, "meta": {..}, "log": {..}}``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gins.errors import InputError
from gins.io.streams import TIME, Log, stream_units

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
    for name, df in log.streams.items():
        write_stream(Path(folder) / f"{name}.parquet", name, df, log.stream_meta.get(name), log.meta)


def read_stream(path: str | os.PathLike):
    """Read one stream file: (name, DataFrame, stream meta, log meta)."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    info = json.loads(raw) if raw else {}
    name = info.get("stream", path.stem)
    df = table.to_pandas()
    if TIME not in df.columns:
        raise InputError(f"{path}: stream table has no 't' column")
    if df[TIME].dtype != np.int64:
        if np.issubdtype(df[TIME].dtype, np.datetime64):
            df[TIME] = df[TIME].astype("datetime64[ns]").astype(np.int64)
        else:
            raise InputError(f"{path}: column 't' must be int64 nanoseconds, found {df[TIME].dtype}")
    return name, df, info.get("meta", {}), info.get("log", {})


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
        name, df, meta, log_meta = read_stream(f)
        log.add(name, df, **meta)
        log.meta.update(log_meta)
    return log
