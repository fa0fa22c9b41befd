"""One input through the pipeline, on a worker: read, filter, smooth, split by dive, stage.

``process_input`` is what a pool process or a Dask worker runs. It takes a small dict of paths and
settings and returns a small dict (the staged files' paths, the dive rows, durations, the error
line); the log and the solution stay on the worker, which reads the input and writes its outputs
by path under the output folder's staging area. It never raises: a bad input comes back as
``ok = False`` with one line saying what is wrong.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from gins.batch import remote
from gins.errors import GinsError, InputError

INS_FILTERS = ("ekf-rk4", "ekf", "kf-rk4")
FILTERS = (*INS_FILTERS, "dr")
MAX_WARNINGS = 20


@dataclass(frozen=True)
class Settings:
    """What, besides the input and the profile, decides a batch's outputs (hashed into the manifest).

    filters : the filters for a log with an IMU (one without gets ``dr``, the only one it supports)
    surface_drift : the dr filter's surface-drift mode (``model`` or ``none``)
    speed_source : Seaglider speed (``hdm``, ``gsm`` or ``model``)
    glider_from : the metadata key naming the glider (None: the first folder level)
    """

    filters: tuple[str, ...] = ("ekf-rk4",)
    surface_drift: str = "model"
    speed_source: str = "hdm"
    glider_from: str | None = None

    def as_dict(self) -> dict:
        return {**asdict(self), "filters": list(self.filters)}


def one_line(text: str, limit: int = 400) -> str:
    """An error message on one line, at most ``limit`` characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


class _Capture(logging.Handler):
    """The gins warnings of this thread's task, kept for the manifest instead of printed."""

    def __init__(self, sink: list[str]):
        super().__init__(logging.WARNING)
        self.sink = sink
        self.thread = threading.get_ident()

    def emit(self, record):
        if record.thread == self.thread and len(self.sink) < MAX_WARNINGS:
            self.sink.append(one_line(record.getMessage()))


@contextlib.contextmanager
def captured(sink: list[str], quiet: bool):
    """Collect the task's gins log warnings (and Python warnings) into ``sink``; with ``quiet``
    (a worker process, or the driver running a task itself) nothing reaches stderr meanwhile."""
    logger = logging.getLogger("gins")
    handler = _Capture(sink)
    saved = (logger.handlers[:], logger.level, logger.propagate)
    if quiet:
        logger.handlers[:] = []
        logger.propagate = False
    logger.addHandler(handler)
    if logger.level == logging.NOTSET or logger.level > logging.WARNING:
        logger.setLevel(logging.WARNING)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
        for w in caught[: max(0, MAX_WARNINGS - len(sink))]:
            sink.append(one_line(f"{w.category.__name__}: {w.message}"))
    finally:
        logger.removeHandler(handler)
        if quiet:
            logger.handlers[:] = saved[0]
            logger.propagate = saved[2]
        logger.setLevel(saved[1])


def _unit(task: dict):
    from gins.nav.mission import Unit

    kind = task["kind"] if task["kind"] in ("seaglider", "slocum") else "log"
    p = Path(task["files"][0])
    return Unit(p.stem if task["kind"] != "parquet" else p.name, kind, tuple(task["files"]))


def _epoch_local_dives(nav: pd.DataFrame, dives: pd.DataFrame | None) -> np.ndarray:
    """The dive within the input of each epoch: the nav's own ``dive`` column (dr), else the INS
    filter's dive table (the last dive begun by then: ``gins.nav.dead_reckoning.dive_numbers``)."""
    from gins.nav.dead_reckoning import dive_numbers

    if "dive" in nav.columns:
        return nav["dive"].to_numpy(dtype=np.int64)
    if dives is None or not len(dives):
        return np.zeros(len(nav), dtype=np.int64)
    dvs = [SimpleNamespace(t_start=int(a), number=int(b)) for a, b in zip(dives["t_start"], dives["dive"],
                                                                          strict=True)]
    return dive_numbers(nav["t"].to_numpy(), dvs)


def _run_one(filt: str, aligned, prof: dict, settings: Settings):
    if filt == "dr":
        from gins.nav.dead_reckoning import DrOptions, run_dr

        return run_dr(aligned, prof, DrOptions(surface_drift=settings.surface_drift, smooth=True))
    from gins.nav.filters import Options, run_filter

    return run_filter(aligned, prof, filt, Options(smooth=True))


def _solve(task: dict, prof: dict, res: dict) -> None:
    from gins.batch.inputs import check_glider_id
    from gins.batch.partition import fleet_dives, nav_rel
    from gins.io.atomic import atomic_dir
    from gins.io.parquet import write_stream
    from gins.nav.mission import dive_number, read_unit

    settings = Settings(**{**task["settings"], "filters": tuple(task["settings"]["filters"])})
    if task.get("profile_patch"):   # the glider's shared magnetometer calibration (gins.batch.calibration)
        prof = {**prof, **task["profile_patch"]}
    unit = _unit(task)
    t0 = time.perf_counter()
    lg = read_unit(unit, settings.speed_source)
    if not any(len(df) for df in lg.streams.values()):
        raise InputError(f"{lg.problems[0]}; no stream could be read" if lg.problems
                         else f"{unit.files[0]}: no stream could be read")
    glider = task["glider"]
    if settings.glider_from:
        value = lg.meta.get(settings.glider_from)
        if value is None or not str(value).strip():
            raise InputError(f"{unit.files[0]}: no metadata key {settings.glider_from!r} to name its glider")
        glider = str(value).strip()
    res["glider"] = check_glider_id(glider)
    has_imu = "imu" in lg and len(lg["imu"]) > 0
    filters = list(settings.filters) if has_imu else ["dr"]
    aligned = lg
    if "align" not in lg.meta:   # as gins pipeline does: sorted, duplicate stamps dropped (and the INS's clocks)
        from gins.align import align

        no_imu_ref = "ahrs" if "ahrs" in lg and len(lg["ahrs"]) else "imu"   # (align's own choice, unsaid)
        aligned = align(lg).log if has_imu else align(lg, reference=no_imu_ref).log
    res["read_s"] = time.perf_counter() - t0
    res["filters"] = filters

    t1 = time.perf_counter()
    digits = "".join(c for c in unit.name[-4:] if c.isdigit())
    first = dive_number(lg, int(digits) if digits else 0)  # the log's own number, else the name's
    whole = task["kind"] in ("seaglider", "slocum")
    navs, dive_rows, metas = [], [], {}
    for f in filters:
        r = _run_one(f, aligned, prof, settings)
        nav = r.nav
        number = fleet_dives(_epoch_local_dives(nav, r.dives), first, whole)
        nav = nav.drop(columns=["dive"], errors="ignore")
        nav.insert(1, "filter", f)
        navs.append((nav, number))
        if r.dives is not None and len(r.dives):
            d = r.dives.copy()
            local = d["dive"].to_numpy(dtype=np.int64)
            d["dive"] = fleet_dives(local, first, whole)
            d.insert(1, "unit_dive", local)   # the dive within its input, as gins pipeline names it
            d.insert(0, "filter", f)
            dive_rows.append(d)
        metas[f"nav.{f}"] = json.dumps(r.meta, default=float, sort_keys=True)
    res["filter_s"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    nav = pd.concat([n for n, _ in navs], ignore_index=True)
    number = np.concatenate([k for _, k in navs])
    res["epochs"] = int(len(nav))
    log_meta = {"gins.version": task["version"], "batch.input": task["rel"], "batch.input_sha256": task["sha256"],
                "batch.glider": res["glider"], "batch.profile_sha": task["profile_sha"],
                "batch.mag_calibration": task.get("calibration_digest") or "none", **metas}
    staged = []
    with atomic_dir(task["staging"]) as tmp:
        for n in np.unique(number):
            part = nav[number == n].reset_index(drop=True)
            name = f"nav-{int(n)}.parquet"
            write_stream(tmp / name, "nav", part, {"frame_id": "map"}, {**log_meta, "batch.dive": str(int(n))})
            staged.append((str(Path(task["staging"]) / name), nav_rel(res["glider"], int(n))))
    res["outputs"] = staged
    res["dives"] = [int(n) for n in np.unique(number)]
    if dive_rows:
        d = pd.concat(dive_rows, ignore_index=True)
        d.insert(0, "t", d["t_start"].to_numpy(dtype=np.int64))
        d.insert(1, "input", task["rel"])
        d.insert(2, "input_sha256", task["sha256"])
        res["dive_rows"] = d
    res["write_s"] = time.perf_counter() - t2


def process_input(task: dict, profile: dict) -> dict:
    """Run one input through the pipeline with ``profile`` (a loaded calibration profile; see the
    module's docstring); returns its summary."""
    res = {"input": task["rel"], "ok": False, "error": None, "glider": task["glider"], "dives": [],
           "outputs": [], "epochs": 0, "warnings": [], "filters": [], "dive_rows": None,
           "read_s": 0.0, "filter_s": 0.0, "write_s": 0.0, "total_s": 0.0, "cpu_s": 0.0}
    t0, c0 = time.perf_counter(), time.process_time()
    if task.get("note"):
        res["warnings"].append(task["note"])
    names: dict[str, str] = {}   # a fetched copy's path: its URL
    with captured(res["warnings"], task.get("quiet", True)):
        try:
            with remote.fetched(task["files"], task["kind"] == "parquet", names) as files:
                _solve({**task, "files": files}, profile, res)
            res["ok"] = True
        except GinsError as exc:
            res["error"] = one_line(exc)
        except MemoryError:
            res["error"] = one_line(f"{task['files'][0]}: out of memory")
        except Exception as exc:  # a library choking on a damaged file, or a bug: this input fails alone
            res["error"] = one_line(f"{task['files'][0]}: {type(exc).__name__}: {exc}")
    if names:
        res["error"] = remote.renamed(res["error"], names)
        res["warnings"] = [remote.renamed(w, names) for w in res["warnings"]]
    res["total_s"] = time.perf_counter() - t0
    res["cpu_s"] = time.process_time() - c0
    return res
