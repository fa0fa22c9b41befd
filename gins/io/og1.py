"""Files of ``gins export og1``: the solution folder it reads, the ``--meta`` TOML, the netCDF it writes.

A pipeline or process output folder OUT holds one solution per filter in ``OUT/nav/<filter>/``:
``nav.parquet`` (the epochs), ``dives.parquet`` (a row per dive) and ``fixes.parquet`` (the GPS
fixes as the filter saw them). The OG1 mapping itself is ``gins.export.og1``.
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from gins.errors import InputError
from gins.export.og1 import DIVE_COLUMNS, FIX_COLUMNS, NAV_COLUMNS
from gins.export.og1_meta import Og1Meta, validate
from gins.io.atomic import atomic_file, check_not_input
from gins.io.parquet import META_KEY

TABLES = {"nav": NAV_COLUMNS, "dives": DIVE_COLUMNS, "fixes": FIX_COLUMNS}
DEFAULT_FILTER = "dr"
INT_COLUMNS = {"t", "t_start", "t_end", "t_down", "t_up", "dive"}
BOOL_COLUMNS = {"underwater", "used"}


def find_solution(out: str | os.PathLike, filter_name: str | None = None) -> tuple[Path, str]:
    """The folder of one solution in OUT and its filter's name.

    ``OUT/nav/<filter_name>`` when a name is given; else ``OUT/nav/dr`` if present, else the
    first ``OUT/nav/*`` (by name) holding a ``nav.parquet``. OUT may also be such a folder itself.
    """
    out = Path(out)
    if not out.exists():
        raise InputError(f"{out}: no such folder")
    if not out.is_dir():
        raise InputError(f"{out}: not a folder (expected a pipeline or process output folder)")
    if (out / "nav.parquet").is_file() and not (out / "nav").is_dir():
        if filter_name is not None and filter_name != out.name:
            raise InputError(f"{out}: is the solution of filter {out.name!r}, not {filter_name!r}")
        return out, out.name
    nav = out / "nav"
    if not nav.is_dir():
        raise InputError(f"{out}: no nav/ folder (expected OUT/nav/<filter>/nav.parquet from gins pipeline or "
                         "gins process)")
    found = sorted(p.name for p in nav.iterdir() if (p / "nav.parquet").is_file())
    if filter_name is not None:
        if not (nav / filter_name).is_dir():
            have = f"; it has {', '.join(found)}" if found else ""
            raise InputError(f"{nav}: no solution of filter {filter_name!r}{have}")
        return nav / filter_name, filter_name
    if (nav / DEFAULT_FILTER).is_dir():
        return nav / DEFAULT_FILTER, DEFAULT_FILTER
    if not found:
        raise InputError(f"{nav}: no <filter>/nav.parquet in this folder")
    return nav / found[0], found[0]


def _read_table(path: Path, required: tuple[str, ...]) -> tuple[pd.DataFrame, dict]:
    """A table of the solution, its columns checked; (frame, its gins metadata)."""
    if not path.is_file():
        raise InputError(f"{path}: no such file (a solution folder holds {', '.join(f'{t}.parquet' for t in TABLES)})")
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable Parquet file ({str(exc).splitlines()[0][:200]})") from None
    missing = [c for c in required if c not in table.column_names]
    if missing:
        raise InputError(f"{path}: lacks the column(s) {', '.join(missing)}")
    try:
        df = table.to_pandas()
    except (pa.ArrowException, ValueError, TypeError) as exc:
        raise InputError(f"{path}: columns of types gins cannot read ({exc})") from None
    for col in df.columns:
        if col not in required and col not in INT_COLUMNS | BOOL_COLUMNS | {"depth", "alt"}:
            continue
        kind = df[col].dtype
        if col in BOOL_COLUMNS:
            if not pd.api.types.is_bool_dtype(kind):
                raise InputError(f"{path}: column {col!r} must be boolean, found {kind}")
        elif col in INT_COLUMNS:
            if not pd.api.types.is_integer_dtype(kind) or pd.api.types.is_bool_dtype(kind):
                raise InputError(f"{path}: column {col!r} must be integer ({'ns' if col != 'dive' else 'dive number'}),"
                                 f" found {kind}")
        elif not pd.api.types.is_numeric_dtype(kind) or pd.api.types.is_bool_dtype(kind):
            raise InputError(f"{path}: column {col!r} must be numeric, found {kind}")
    raw = (table.schema.metadata or {}).get(META_KEY)
    info = {}
    if raw:
        try:
            info = json.loads(raw)
        except ValueError:
            info = {}
    return df, info if isinstance(info, dict) else {}


def _nav_info(info: dict) -> dict:
    """The solution's own metadata (filter, sources, warnings) from nav.parquet's gins metadata:
    the log meta ``nav`` (JSON) that ``gins process`` writes, else the top level."""
    log_meta = info.get("log") if isinstance(info.get("log"), dict) else {}
    nav = log_meta.get("nav")
    if isinstance(nav, str):
        try:
            nav = json.loads(nav)
        except ValueError:
            nav = None
    if isinstance(nav, dict):
        return nav
    return {k: v for k, v in info.items() if k not in ("stream", "units", "meta", "log")}


def read_solution(folder: str | os.PathLike):
    """(nav, dives, fixes, nav_info) of one solution folder; an ``InputError`` naming the file on a
    missing or corrupt table or a missing column."""
    folder = Path(folder)
    nav, info = _read_table(folder / "nav.parquet", NAV_COLUMNS)
    if "depth" not in nav and "alt" not in nav:
        raise InputError(f"{folder / 'nav.parquet'}: lacks the column depth (or alt)")
    if not len(nav):
        raise InputError(f"{folder / 'nav.parquet'}: no epochs")
    dives, _ = _read_table(folder / "dives.parquet", DIVE_COLUMNS)
    if dives["dive"].duplicated().any():
        raise InputError(f"{folder / 'dives.parquet'}: dive numbers repeat")
    fixes, _ = _read_table(folder / "fixes.parquet", FIX_COLUMNS)
    return nav, dives, fixes, _nav_info(info)


def read_meta(path: str | os.PathLike) -> Og1Meta:
    """The ``--meta`` TOML, checked (see ``gins.export.og1_meta``)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with open(p, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not valid TOML (not UTF-8 text)") from None
    except ValueError as exc:   # tomllib's int() of an integer of more than 4,300 digits
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    return validate(doc, str(path))


def write(ds, path: str | os.PathLike, inputs=()) -> None:
    """Write an OG1 dataset as netCDF-4 (netCDF4 engine), atomically: the file appears complete or
    not at all; an existing file is replaced only once the new one is whole."""
    check_not_input(path, inputs)
    data = ds.to_netcdf(format="NETCDF4", engine="netcdf4")   # the file's bytes, made in memory
    with atomic_file(path) as fh:
        fh.write(data)
