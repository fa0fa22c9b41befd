"""The batch's outputs as one Hive-partitioned dataset, and the fleet's dive numbers.

Layout under the output folder::

    nav/glider=<id>/dive=<n>/nav.parquet     the solution's epochs of one dive (every filter run:
                                             a ``filter`` column), from one input
    dives/glider=<id>/dives.parquet          a row per dive and filter (the DAC with its std, ...)

``glider`` and ``dive`` are partition keys (in the paths, not in the files), so DuckDB
(``hive_partitioning``), ``pyarrow.dataset`` (``partitioning="hive"``), pandas and Spark read the
fleet as one table with those two columns.

Dive numbers: a Seaglider dive or a Slocum segment is one dive, numbered as ``gins pipeline``
numbers a mission's units (the log's ``dive`` metadata, which the Seaglider importer takes from
the file, else the digits in the last four characters of its name), every epoch of it in that dive. A log (MCAP,
Parquet) may hold several dives: the first takes the log's number (same rule; 0 without one) and
the next ones the numbers after it; the epochs before the first dive's start go with the first.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from gins.io.atomic import fsync_dir

NAV_DIR = "nav"
DIVES_DIR = "dives"


def nav_rel(glider: str, dive: int) -> str:
    """The nav file of a glider's dive, relative to the output folder."""
    return f"{NAV_DIR}/glider={glider}/dive={int(dive)}/nav.parquet"


def dives_rel(glider: str) -> str:
    """A glider's dive table, relative to the output folder."""
    return f"{DIVES_DIR}/glider={glider}/dives.parquet"


def fleet_dives(local: np.ndarray, first: int, whole_input: bool) -> np.ndarray:
    """The fleet dive number of each epoch or dive-table row.

    Parameters
    ----------
    local : the dive within the input (1, 2, ...; 0 before the first dive's start)
    first : the input's own dive number (``gins.nav.mission``'s rule)
    whole_input : True for a vendor dive file (one dive: every row gets ``first``)
    """
    local = np.asarray(local, dtype=np.int64)
    if whole_input:
        return np.full(len(local), int(first), dtype=np.int64)
    return int(first) + np.maximum(local, 1) - 1


def publish(staged: str | os.PathLike, target: str | os.PathLike) -> None:
    """Move a complete staged file into its place in the dataset (a rename: readers see the old
    file or the new one, never a part)."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    os.replace(staged, target)
    fsync_dir(target.parent)


def remove(out: Path, rels) -> None:
    """Remove output files (relative to ``out``) and the partition folders they leave empty; a
    path that would leave ``out`` (``..``, a link out of it: a damaged or hostile manifest) is
    never followed."""
    inside = Path(out).resolve()
    for rel in rels:
        p = out / rel
        try:
            real = p.resolve()
        except (OSError, RuntimeError):   # a loop of links (RuntimeError up to Python 3.12): not followed
            continue
        if not real.is_relative_to(inside) or ".." in Path(rel).parts:
            continue
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
        d = p.parent
        while d != out and d.is_relative_to(out):
            try:
                d.rmdir()
            except OSError:
                break
            d = d.parent


def nav_files(out: Path) -> set[str]:
    """Every ``nav/glider=*/dive=*/nav.parquet`` in the output folder (relative paths)."""
    root = out / NAV_DIR
    if not root.is_dir():
        return set()
    return {p.relative_to(out).as_posix() for p in root.glob("glider=*/dive=*/nav.parquet")}


def dives_files(out: Path) -> set[str]:
    """Every ``dives/glider=*/dives.parquet`` in the output folder (relative paths)."""
    root = out / DIVES_DIR
    if not root.is_dir():
        return set()
    return {p.relative_to(out).as_posix() for p in root.glob("glider=*/dives.parquet")}
