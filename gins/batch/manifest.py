"""The batch manifest ``OUT/manifest.parquet``: a row per input, the record a run resumes from.

Columns:

============== =============================================================================
glider         the glider the input belongs to
input          its path relative to the source folder (``/`` separators): the row's key
kind           ``seaglider``, ``slocum``, ``mcap`` or ``parquet``
input_sha256   SHA-256 of the input (``gins.batch.inputs.input_sha256``)
status         ``done`` (processed by the last run that saw it), ``skipped`` (done by an earlier
               run with the same input, profile, settings and version: its outputs kept) or
               ``failed``
error          the one-line error of a failed input (null otherwise)
filters        the filters run, comma-separated
dives          the fleet dive numbers of its outputs (a failed input that shares a dive with
               another keeps them: the claim that failed it)
outputs        its output files, relative to the output folder
epochs         solution epochs written, over all filters
dive_rows      rows it has in its glider's dives.parquet
warnings       what the readers and filters warned about (at most 20 lines)
profile_sha    ``gins.profile.digest`` of the profile
options_sha    SHA-256 (16 hex) of the settings that decide the outputs (filters, surface drift,
               speed source, glider key, and the digest of the glider's shared magnetometer
               calibration when it has one: ``gins.batch.calibration``)
gins_version   the gins version that made the outputs
read_s ...     seconds to read (and align), to filter and smooth, to write, and in all
               (``total_s``); ``cpu_s`` the worker's CPU seconds (below total_s on a busy machine)
processed_at   when it was processed (UTC, ISO 8601)
============== =============================================================================
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from gins.batch.inputs import GLIDER_ID
from gins.batch.partition import DIVES_DIR, NAV_DIR
from gins.errors import InputError
from gins.io.atomic import atomic_file

NAME = "manifest.parquet"
STATUSES = ("done", "skipped", "failed")
META_KEY = b"gins.batch"
_ID = GLIDER_ID.pattern[1:-1]
_OUTPUT = re.compile(rf"{NAV_DIR}/glider={_ID}/dive=-?[0-9]{{1,19}}/nav\.parquet"
                     rf"|{DIVES_DIR}/glider={_ID}/dives\.parquet")   # what a row's outputs may name

SCHEMA = pa.schema([
    ("glider", pa.string()),
    ("input", pa.string()),
    ("kind", pa.string()),
    ("input_sha256", pa.string()),
    ("status", pa.string()),
    ("error", pa.string()),
    ("filters", pa.string()),
    ("dives", pa.list_(pa.int64())),
    ("outputs", pa.list_(pa.string())),
    ("epochs", pa.int64()),
    ("dive_rows", pa.int64()),
    ("warnings", pa.list_(pa.string())),
    ("profile_sha", pa.string()),
    ("options_sha", pa.string()),
    ("gins_version", pa.string()),
    ("read_s", pa.float64()),
    ("filter_s", pa.float64()),
    ("write_s", pa.float64()),
    ("total_s", pa.float64()),
    ("cpu_s", pa.float64()),
    ("processed_at", pa.string()),
])


def options_sha(settings: dict) -> str:
    """A short hash of the settings (a JSON object)."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def read(path: str | os.PathLike) -> tuple[dict[str, dict], dict]:
    """The rows by input, and the run metadata, of a manifest; ``({}, {})`` when there is none.

    A file that is not a gins batch manifest is refused (never overwritten)."""
    path = Path(path)
    if not path.exists():
        return {}, {}
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{path}: not a readable Parquet file ({exc}); move it away to start anew") from None
    missing = [f.name for f in SCHEMA if f.name not in table.column_names]
    if missing:
        raise InputError(f"{path}: not a gins batch manifest (no column {', '.join(missing)})")
    rows = table.select(SCHEMA.names).to_pylist()
    bad = sorted({str(r["status"]) for r in rows} - set(STATUSES))
    if bad:
        raise InputError(f"{path}: unknown status {', '.join(bad)}")
    for r in rows:   # paths the run removes and checks: never outside the output folder
        wrong = [o for o in r["outputs"] or () if not isinstance(o, str) or not _OUTPUT.fullmatch(o)]
        if r["glider"] is not None and not GLIDER_ID.fullmatch(r["glider"]):
            wrong.insert(0, f"glider {r['glider']!r}")
        if wrong:
            raise InputError(f"{path}: the row of {str(r['input'])[:200]!r} names {str(wrong[0])[:200]!r}, not a "
                             f"file of the dataset (nav/glider=<id>/dive=<n>/nav.parquet); move it away to start anew")
    raw = (table.schema.metadata or {}).get(META_KEY, b"{}")
    try:
        meta = json.loads(raw)
    except ValueError:
        meta = {}
    return {r["input"]: r for r in rows}, meta


def write(path: str | os.PathLike, rows: dict[str, dict], meta: dict) -> None:
    """Write the manifest atomically (rows in input order)."""
    ordered = [rows[k] for k in sorted(rows)]
    table = pa.Table.from_pylist(ordered, schema=SCHEMA)
    table = table.replace_schema_metadata({META_KEY: json.dumps(meta, sort_keys=True).encode()})
    with atomic_file(path) as fh:
        pq.write_table(table, fh, compression="zstd")


def reusable(row: dict | None, sha: str, profile_sha: str, opts_sha: str, version: str) -> bool:
    """Whether a row was made from the same input, profile, settings and gins version."""
    return (row is not None and row["input_sha256"] == sha and row["profile_sha"] == profile_sha
            and row["options_sha"] == opts_sha and row["gins_version"] == version)
