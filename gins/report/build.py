"""``report`` as a library call: solutions + reference log -> metrics.json, figures, report.html."""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from gins.errors import InputError
from gins.io.atomic import atomic_dir
from gins.io.parquet import read_stream
from gins.io.streams import Log
from gins.report import figures, metrics, render


def load_solution(path: str) -> tuple[str, pd.DataFrame]:
    """A nav solution: a nav.parquet file or a folder holding one; its name from its metadata.

    The solution's metadata (filter, divergence, ...) and its per-dive table (dives.parquet beside
    it) travel in ``df.attrs["gins"]`` as ``{"meta": dict, "dives": DataFrame | None}``."""
    p = Path(path)
    f = p / "nav.parquet" if p.is_dir() else p
    if not f.is_file():
        raise InputError(f"{path}: no nav.parquet here")
    _, df, _, log_meta = read_stream(f)
    need = {"t", "lat", "lon", "heading", "pitch", "roll"}
    if not need <= set(df.columns):
        raise InputError(f"{f}: not a navigation solution (lacks {', '.join(sorted(need - set(df.columns)))})")
    meta: dict = {}
    if "nav" in log_meta:
        try:
            meta = dict(json.loads(log_meta["nav"]))
        except (ValueError, TypeError):
            meta = {}
    dives = None
    if (f.parent / "dives.parquet").is_file():
        _, dives, _, _ = read_stream(f.parent / "dives.parquet")
    df.attrs["gins"] = {"meta": meta, "dives": dives}
    return meta.get("filter") or (p.name if p.is_dir() else p.parent.name), df


REPORT_FILE = re.compile(r"[A-Za-z0-9_.-]+\.png|metrics\.json|report\.html")   # what a report folder holds


@contextlib.contextmanager
def report_folder(out_dir: str | Path) -> Iterator[Path]:
    """A temporary folder to write a report into, which takes the place of ``out_dir`` once
    complete (``gins.io.atomic.atomic_dir``): a report killed mid-write leaves the previous one
    or nothing. An existing ``out_dir`` must be a report (figures, metrics.json, report.html):
    a folder holding anything else is not replaced."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"output {out} exists and is not a folder")
    if out.is_dir():
        other = sorted(p.name for p in out.iterdir() if not (p.is_file() and REPORT_FILE.fullmatch(p.name)))
        if other:
            raise InputError(f"{out}: the folder exists and holds more than a report ({', '.join(other[:3])}"
                             f"{', ...' if len(other) > 3 else ''}); choose another output")
    with atomic_dir(out) as tmp:
        yield tmp


#: the error figures: (reference, quantity)
FIGURES = [(ref, q) for ref in ("ahrs", "gps", "truth") for q in ("heading", "pitch", "roll", "east", "north", "up")]


def build_report(solutions: dict[str, pd.DataFrame], reference: Log, out_dir: str | None,
                 title: str = "gins accuracy report", progress=None) -> dict:
    """Compute the metrics; with ``out_dir`` also write metrics.json, the figures and report.html.

    ``progress(fraction)``, when given, is called as the metrics and each figure are done."""
    if not any(s in reference.streams for s in ("ahrs", "gps", "truth")):
        raise InputError(f"{reference.source}: the reference log has no ahrs, gps or truth stream")
    n_parts = 1 + (len(FIGURES) + 3 if out_dir is not None else 0)   # metrics, error figures, track, current, html
    done = [0]

    def tick():
        done[0] += 1
        if progress is not None:
            progress(done[0] / n_parts)

    m, series = metrics.metrics(solutions, reference)
    tick()
    if out_dir is None:
        return m
    with report_folder(out_dir) as tmp:
        figs = _write_report(m, series, solutions, reference, tmp, title, tick)
    m["_figures"] = [str(Path(out_dir) / Path(p).name) for p in figs]
    return m


def _write_report(m: dict, series, solutions: dict[str, pd.DataFrame], reference: Log, out: Path,
                  title: str, tick) -> list[str]:
    """The figures, metrics.json and report.html into ``out`` (``tick()`` after each); returns the
    figures' paths."""
    t0 = min(int(df["t"].iloc[0]) for df in solutions.values())
    figs = []
    for ref, q in FIGURES:
        p = out / f"{ref}_{q}_error.png"
        if figures.error_figure(q, ref, series, solutions, t0, str(p)):
            figs.append(str(p))
        tick()
    origin = metrics.local_origin(reference.streams.get("gps"), next(iter(solutions.values())))
    figures.track_figure(solutions, reference, origin, str(out / "track.png"))
    figs.insert(0, str(out / "track.png"))
    tick()
    if figures.current_figure(solutions, reference, t0, str(out / "current.png")):
        figs.insert(1, str(out / "current.png"))
    tick()
    with open(out / "metrics.json", "w") as f:
        json.dump(_clean(m), f, indent=2)
    with open(out / "report.html", "w") as f:
        f.write(render.html_report(m, figs, title, str(reference.source)))
    tick()
    return figs


def _clean(o):
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items() if not k.startswith("_")}
    if isinstance(o, list):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o
