"""``run_batch``: every log under a source folder through the pipeline, resumable, into one dataset.

The driver (this module) finds the inputs, hashes them, decides from the manifest what to run,
hands the rest to an executor (``gins.batch.executors``) and, as each input comes back, publishes
its staged files into the dataset and records its row. Order of writes, so that a kill at any
point leaves a manifest that is true: an input's files are published, then its glider's
dives.parquet is rewritten, then the manifest (after the first input, every ``FLUSH_S`` seconds
and at the end). The next run removes whatever a killed run published without recording it (and re-runs that input).

Two inputs that give the same glider's same dive (a copied dive file, two logs numbered alike)
both fail, each naming the other, and keep their claim on the dive: which of them finished first
does not change the outcome.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import shutil
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import gins
from gins.batch import calibration, executors, manifest, partition, remote
from gins.batch.dives import DiveTables
from gins.batch.inputs import Input, discover, hash_all
from gins.batch.worker import FILTERS, Settings, one_line
from gins.errors import InputError

FLUSH_S = 2.0
WORK = "_work"
OURS = {manifest.NAME, partition.NAV_DIR, partition.DIVES_DIR, calibration.CAL_DIR, "report", WORK}


@dataclass
class BatchResult:
    """What a run did. ``rows``: the manifest after it, by input."""

    src: str
    out: str
    rows: dict[str, dict]
    processed: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    executor: str = "inline"
    workers: int = 1
    elapsed_s: float = 0.0
    driver_cpu_s: float = 0.0
    report: str | None = None
    calibrations: dict[str, calibration.GliderCalibration] = field(default_factory=dict)

    def counts(self) -> dict[str, int]:
        c = {s: 0 for s in manifest.STATUSES}
        for r in self.rows.values():
            c[r["status"]] += 1
        return c

    def summary(self) -> dict:
        """A JSON-ready summary: counts, per glider, failures, throughput."""
        gliders: dict[str, dict] = {}
        for r in sorted(self.rows.values(), key=lambda r: r["input"]):
            g = gliders.setdefault(r["glider"], {"inputs": 0, "done": 0, "skipped": 0, "failed": 0, "dives": 0,
                                                 "epochs": 0})
            g["inputs"] += 1
            g[r["status"]] += 1
            if r["status"] != "failed":
                g["dives"] += len(r["dives"])
                g["epochs"] += int(r["epochs"] or 0)
        ran = [self.rows[k] for k in self.processed if k in self.rows]
        dives_ran = sum(len(r["dives"]) for r in ran if r["status"] == "done")
        return {"src": self.src, "out": self.out, "executor": self.executor, "workers": self.workers,
                "elapsed_s": self.elapsed_s, "driver_cpu_s": self.driver_cpu_s, "inputs": len(self.rows),
                **self.counts(),
                "processed": len(self.processed), "dives_processed": dives_ran,
                "dives_per_s": dives_ran / self.elapsed_s if self.elapsed_s > 0 else None,
                "removed": self.removed, "ignored": self.ignored, "gliders": gliders,
                "failures": [{"input": r["input"], "glider": r["glider"], "error": r["error"]}
                             for r in sorted(self.rows.values(), key=lambda r: r["input"]) if r["status"] == "failed"],
                "calibrations": {g: {"digest": c.digest, "dives": (c.record or {}).get("dives", []),
                                     "error": c.error} for g, c in sorted(self.calibrations.items())},
                "manifest": str(Path(self.out) / manifest.NAME), "report": self.report}


@contextlib.contextmanager
def _locked(out: Path):
    """One run at a time on an output folder (an advisory lock, released when the process ends)."""
    (out / WORK).mkdir(parents=True, exist_ok=True)
    fh = open(out / WORK / "lock", "a+")  # held for the run
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(f"{out}: another gins batch run is writing there") from None
        yield
    finally:
        fh.close()


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    if out.is_dir() and not (out / manifest.NAME).exists():
        foreign = sorted(e.name for e in out.iterdir() if e.name not in OURS)
        if foreign:
            raise InputError(f"{out}: not empty and not a gins batch output (it holds {', '.join(foreign[:3])}); "
                             "choose a new folder")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


class _Run:
    """The driver's state during one run."""

    def __init__(self, src: Path, out: Path, profile_sha: str, settings: Settings, progress):
        self.src, self.out = src, out
        self.profile_sha = profile_sha
        self.settings = settings
        self.options_sha = manifest.options_sha(settings.as_dict())
        self.calibrations: dict[str, calibration.GliderCalibration] = {}
        self.version = gins.__version__
        self.progress = progress
        self.rows: dict[str, dict] = {}
        self.dives = DiveTables(out)
        self.claims: dict[tuple[str, int], set[str]] = {}
        # this run's own staging folder: a worker orphaned by a killed run cannot write into it
        self.staging = out / WORK / "staging" / uuid.uuid4().hex[:12]

    # --- claims on (glider, dive) ---
    def claim(self, row: dict) -> None:
        for d in row["dives"]:
            self.claims.setdefault((row["glider"], int(d)), set()).add(row["input"])

    def unclaim(self, row: dict | None) -> None:
        if row is None:
            return
        for d in row["dives"]:
            s = self.claims.get((row["glider"], int(d)))
            if s is not None:
                s.discard(row["input"])

    def options_of(self, folder_glider: str) -> str:
        """The options hash of a glider's inputs: the settings, and its shared calibration's digest."""
        c = self.calibrations.get(folder_glider)
        if c is None or c.digest is None:
            return self.options_sha
        return manifest.options_sha({**self.settings.as_dict(), "mag_calibration": c.digest})

    # --- rows ---
    def row(self, inp: Input, sha: str, status: str, res: dict | None = None, error: str | None = None,
            dives=(), outputs=()) -> dict:
        res = res or {}
        return {"glider": res.get("glider") or inp.folder_glider, "input": inp.rel, "kind": inp.kind,
                "input_sha256": sha, "status": status, "error": error, "filters": ",".join(res.get("filters", [])),
                "dives": [int(d) for d in dives], "outputs": list(outputs), "epochs": int(res.get("epochs", 0)),
                "dive_rows": 0 if res.get("dive_rows") is None or status == "failed" else len(res["dive_rows"]),
                "warnings": list(res.get("warnings", [])), "profile_sha": self.profile_sha,
                "options_sha": self.options_of(inp.folder_glider), "gins_version": self.version,
                "read_s": float(res.get("read_s", 0.0)), "filter_s": float(res.get("filter_s", 0.0)),
                "write_s": float(res.get("write_s", 0.0)), "total_s": float(res.get("total_s", 0.0)),
                "cpu_s": float(res.get("cpu_s", 0.0)),
                "processed_at": _now()}

    def drop_outputs(self, row: dict | None, keep=()) -> None:
        """Remove a row's files from the dataset (but ``keep``, and a dive's file that another done
        input has published since) and its dive rows."""
        if row is None:
            return
        taken = {partition.nav_rel(row["glider"], d) for d in row["dives"]
                 if any(o != row["input"] and self.rows.get(o, {}).get("status") in ("done", "skipped")
                        for o in self.claims.get((row["glider"], int(d)), ()))}
        partition.remove(self.out, [o for o in row["outputs"] if o.startswith(partition.NAV_DIR + "/")
                                    and o not in keep and o not in taken])
        self.dives.drop(row["glider"], row["input"])

    def intact(self, row: dict) -> bool:
        """A done row's files are all there, and its glider's dives.parquet holds its rows."""
        if not all((self.out / o).is_file() for o in row["outputs"]):
            return False
        return self.dives.count(row["glider"], row["input"], row["input_sha256"]) == row["dive_rows"]

    def evict(self, rel: str, error: str) -> None:
        """Fail an input already recorded (done, or failed on a claim), keeping its claim."""
        old = self.rows[rel]
        if old["status"] != "failed":
            self.drop_outputs(old)
        self.rows[rel] = {**old, "status": "failed", "error": error, "outputs": [], "dive_rows": 0,
                          "processed_at": _now()}

    def commit(self, inp: Input, sha: str, res: dict) -> None:
        """Publish an input's result (or record its failure)."""
        old = self.rows.get(inp.rel)
        self.unclaim(old)
        staged = [s for s, _ in res["outputs"]]
        if res["ok"]:
            g = res["glider"]
            others = sorted({o for d in res["dives"] for o in self.claims.get((g, int(d)), set())} - {inp.rel})
            if others:
                shared = sorted({int(d) for d in res["dives"] for o in others
                                 if o in self.claims.get((g, int(d)), set())})
                dv = ", ".join(map(str, shared))
                for o in others:
                    self.evict(o, f"glider {g} dive {dv}: also in input {inp.rel}")
                self.drop_outputs(old)
                row = self.row(inp, sha, "failed", res, error=f"glider {g} dive {dv}: also in input "
                               f"{', '.join(others)} (one dive, one input: remove the copy, or give the logs "
                               "distinct dive numbers)", dives=res["dives"])
                self.claim(row)
                self.rows[inp.rel] = row
                for s in staged:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(s)
                return
            finals = [f for _, f in res["outputs"]]
            for s, f in res["outputs"]:
                partition.publish(s, self.out / f)
            self.drop_outputs(old, keep=set(finals) if old and old["glider"] == g else ())
            self.dives.set(g, inp.rel, res["dive_rows"])
            outputs = finals + ([partition.dives_rel(g)] if res["dive_rows"] is not None else [])
            row = self.row(inp, sha, "done", res, dives=res["dives"], outputs=outputs)
            self.claim(row)
        else:
            self.drop_outputs(old)
            row = self.row(inp, sha, "failed", res, error=res["error"])
        self.rows[inp.rel] = row
        with contextlib.suppress(OSError):
            shutil.rmtree(self.staging / _key(inp.rel))


def _key(rel: str) -> str:
    return hashlib.sha256(rel.encode()).hexdigest()[:16]


def run_batch(src: str | os.PathLike, profile_path: str | os.PathLike, out: str | os.PathLike,
              settings: Settings | None = None, jobs: int | None = None, dask: str | None = None,
              executor=None, retry_failed: bool = False, report: bool = True,
              progress: Callable[[dict], None] | None = None) -> BatchResult:
    """Process every log under ``src`` into ``out`` (see the module's and ``gins.batch``'s docstrings).

    Parameters
    ----------
    src : the source folder (``SRC/<glider>/...``)
    profile_path : the calibration profile (TOML)
    out : the output folder (manifest.parquet, nav/, dives/, report/)
    settings : filters and the other settings that decide the outputs
    jobs : local worker processes (default: the core count; 1: in this process)
    dask : a Dask scheduler address, or ``local:N``
    executor : an executor object instead (e.g. ``gins.batch.executors.Dask(client=...)``)
    retry_failed : run again the inputs that failed with the same content and settings
    report : write OUT/report/ (report.json, report.html)
    progress : called with {"done", "failed", "skipped", "total", "input", "error"} as inputs finish
    """
    from gins import profile
    from gins.io.atomic import check_not_input

    t_start, c_start = time.perf_counter(), time.process_time()
    settings = settings or Settings()
    bad = [f for f in settings.filters if f not in FILTERS]
    if bad or not settings.filters:
        raise InputError(f"unknown filter(s) {', '.join(bad) or '(none)'}; choose from {', '.join(FILTERS)}")
    out = Path(remote.local_out(str(out)))
    if remote.is_url(str(src)):   # read by URL (gins.batch.remote); listed (and refused if absent) below
        src = str(src)
        check_not_input(out, [profile_path])
    else:
        src = Path(src)
        if not src.is_dir():
            raise InputError(f"{src}: no such folder")
        check_not_input(out, [src, profile_path])
    prof = profile.load(profile_path)
    _check_out(out)
    ex = executor or executors.make(jobs, dask, os.cpu_count)   # a cluster out of reach: said before any work
    try:
        out.mkdir(parents=True, exist_ok=True)
        with _locked(out):
            res = _run_locked(src, out, prof, profile.digest(prof), settings, ex, retry_failed, report, progress,
                              t_start, str(profile_path))
        # the driver's own CPU: finding, hashing, publishing, the manifest (not the inputs it ran itself)
        own = sum(res.rows[k]["cpu_s"] for k in res.processed if k in res.rows) if ex.name == "inline" else 0.0
        res.driver_cpu_s = max(0.0, time.process_time() - c_start - own)
        return res
    finally:
        if executor is None:
            ex.close()


def _calibrations(run: _Run, inputs: list[Input], hashes: dict, prof: dict, ex, progress,
                  quiet: bool) -> dict[str, calibration.GliderCalibration]:
    """Each glider's shared magnetometer calibration (``gins.batch.calibration``): the one kept
    under OUT when made from the same dives, profile and version, else fitted now on the executor
    (a task per glider), before any dive is dispatched."""
    if run.settings.glider_from:
        return {}
    by = calibration.seaglider_dives(inputs)
    cals, keys, tasks = {}, {}, []
    for g, dives in by.items():
        keys[g] = calibration.key_of(dives, hashes, run.profile_sha, run.settings.speed_source, run.version)
        kept = calibration.load(run.out, g, keys[g])
        if kept is not None:
            cals[g] = kept
        else:
            tasks.append(calibration.task(g, keys[g], dives, run.settings.speed_source, quiet))
    for k, res in enumerate(ex.run(tasks, prof, fn=calibration.calibrate)):
        c = calibration.from_result(res, keys[res["glider"]])
        calibration.save(run.out, c)
        cals[c.glider] = c
        if progress is not None:
            progress({"stage": "calibration", "done": k + 1, "total": len(tasks), "glider": c.glider,
                      "error": c.error})
    calibration.remove_others(run.out, set(by))
    return cals


def _calibration_fields(c: calibration.GliderCalibration | None) -> dict:
    """What a dive's task carries of its glider's calibration: the profile sections to apply, their
    digest, and the warning line its manifest row gets."""
    if c is None:
        return {}
    if c.error is not None:
        return {"note": f"no glider-wide magnetometer calibration ({c.error}); this dive fits its own"}
    if c.patch is None:
        return {}
    n = len((c.record or {}).get("dives", []))
    return {"profile_patch": c.patch, "calibration_digest": c.digest,
            "note": f"magnetometer calibrated once for glider {c.glider} from {n} dive(s) ({c.digest}); "
                    "every dive applies it"}


def _run_locked(src, out, prof, profile_sha, settings, ex, retry_failed, report, progress, t_start,
                profile_path) -> BatchResult:
    run = _Run(src, out, profile_sha, settings, progress)
    inputs, ignored = discover(src)
    if not inputs:   # an unmounted share or a mistyped folder must not empty the dataset
        raise InputError(f"{src}: no logs found (MCAP files, Parquet folders, Seaglider p*.nc, Slocum .dbd)"
                         + (f"; {len(ignored)} other file(s) passed over" if ignored else ""))
    rows, _ = manifest.read(out / manifest.NAME)
    run.rows = rows
    shutil.rmtree(run.staging.parent, ignore_errors=True)   # a killed run's unpublished files
    present = {i.rel: i for i in inputs}
    removed = sorted(r for r in rows if r not in present)
    run.dives.load()
    for rel in removed:
        run.drop_outputs(rows.pop(rel))
    hashes = hash_all(inputs)
    quiet_tasks = ex.name != "dask"   # a Dask worker may be a thread of this process: keep its logging
    run.calibrations = _calibrations(run, inputs, hashes, prof, ex, progress, quiet_tasks)

    # what the dataset holds must be what the manifest says is done
    recorded = {(r["glider"], r["input"]) for r in rows.values() if r["status"] in ("done", "skipped")}
    run.dives.keep_only(recorded)
    keep = {o for r in rows.values() if r["status"] in ("done", "skipped") for o in r["outputs"]}
    partition.remove(out, partition.nav_files(out) - keep)

    todo: list[Input] = []
    for inp in inputs:
        row, sha = rows.get(inp.rel), hashes[inp.rel]
        if isinstance(sha, OSError):
            run.drop_outputs(row)
            rows[inp.rel] = run.row(inp, "", "failed",
                                    error=one_line(f"{sha.filename or inp.path}: cannot be read ({sha.strerror})"))
            continue
        same = manifest.reusable(row, sha, run.profile_sha, run.options_of(inp.folder_glider), run.version)
        if same and row["status"] in ("done", "skipped") and run.intact(row):
            row["status"] = "skipped"
        elif same and row["status"] == "failed" and not retry_failed:
            pass
        else:
            todo.append(inp)
    todo_rel = {i.rel for i in todo}
    for r in rows.values():
        if r["input"] not in todo_rel and (r["status"] != "failed" or r["dives"]):
            run.claim(r)

    meta = {"src": src if isinstance(src, str) else str(src.resolve()), "profile": profile_path,
            "profile_sha": profile_sha, "settings": settings.as_dict(), "gins_version": run.version}
    result = BatchResult(str(src), str(out), rows, removed=removed, ignored=ignored, executor=ex.name,
                         workers=ex.workers, calibrations=run.calibrations)
    tasks = [{"rel": i.rel, "key": f"{run.staging.name}-{_key(i.rel)}", "kind": i.kind, "files": list(i.files),
              "glider": i.folder_glider,
              "sha256": hashes[i.rel], "settings": settings.as_dict(), "profile_sha": profile_sha,
              "version": run.version, "staging": str((run.staging / _key(i.rel)).absolute()), "quiet": quiet_tasks,
              **_calibration_fields(run.calibrations.get(i.folder_glider))}
             for i in todo]
    counts = {"done": 0, "failed": 0, "skipped": len(inputs) - len(todo)}
    last_flush = time.perf_counter()

    def flush():
        run.dives.flush()
        manifest.write(out / manifest.NAME, run.rows, meta)

    try:
        flush()
        for res in ex.run(tasks, prof):
            inp = present[res["input"]]
            run.commit(inp, hashes[inp.rel], res)
            result.processed.append(inp.rel)
            ok = run.rows[inp.rel]["status"] == "done"
            counts["done" if ok else "failed"] += 1
            if progress is not None:
                progress({**counts, "total": len(inputs), "input": inp.rel, "error": run.rows[inp.rel]["error"]})
            # the first result at once (the manifest shows the run under way), then every FLUSH_S
            if len(result.processed) == 1 or time.perf_counter() - last_flush >= FLUSH_S:
                flush()
                last_flush = time.perf_counter()
    finally:
        flush()
        shutil.rmtree(run.staging.parent, ignore_errors=True)
    if report:
        from gins.batch.report import write_report

        result.report = write_report(out, run.rows, run.dives.all())
    result.elapsed_s = time.perf_counter() - t_start
    return result
