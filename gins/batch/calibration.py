"""A glider's magnetometer calibration, fitted once for all its dives, as ``gins pipeline`` fits a mission's.

``gins.nav.mission.mission_calibration`` (the one home of the rule) fits the magnetometer on up
to 10 of a mission's Seaglider dives spread over it, when the profile's ``[mag]`` does not fit the
sensor; every dive then applies that calibration instead of fitting its own. The batch treats each
glider's Seaglider dives as its mission: the fit is made once per glider, before its dives are
dispatched (on the executor: a task per glider), and the workers get it by value in each task, as
the ``mag`` and ``meta`` sections it puts into the profile (a few hundred bytes).

A glider's calibration is kept in ``OUT/calibration/<glider>.json`` with the key it was made
under: the SHA-256 of every one of the glider's Seaglider dives, the profile's hash, the speed
source and the gins version. A run whose key is unchanged reads it instead of fitting again; a
changed dive (or profile, ...) fits it again, and its ``digest`` (the hash of what the workers
apply) is part of the glider's options hash in the manifest, so a calibration whose numbers
changed runs the glider's dives again, and one that came out the same does not.

With ``--glider-from`` the glider is known only once a log is read, so no calibration is shared:
each dive fits its own (as before).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

from gins.batch import remote
from gins.batch.inputs import Input
from gins.io.atomic import atomic_file

log = logging.getLogger(__name__)

CAL_DIR = "calibration"


@dataclass
class GliderCalibration:
    """A glider's shared calibration.

    Attributes
    ----------
    glider : the glider (its folder under SRC)
    key : what it was made from (see the module docstring)
    patch : the profile sections every dive applies (``{"mag": ..., "meta": ...}``), None when the
        glider has none (no raw magnetometer, the profile's own ``[mag]`` fits, too little coverage)
    record : what ``mission_calibration`` reports (dives fitted on, residuals, ...), None without one
    error : one line when the fit could not be made (each dive then fits its own)
    """

    glider: str
    key: str
    patch: dict | None = None
    record: dict | None = None
    error: str | None = None

    @property
    def digest(self) -> str | None:
        """16 hex of what the workers apply (None: nothing shared)."""
        if self.patch is None:
            return None
        return hashlib.sha256(json.dumps(self.patch, sort_keys=True).encode()).hexdigest()[:16]


def seaglider_dives(inputs: list[Input]) -> dict[str, list[Input]]:
    """Each glider's Seaglider dives, in path order (the order ``gins pipeline`` takes a folder's)."""
    by: dict[str, list[Input]] = {}
    for i in inputs:
        if i.kind == "seaglider":
            by.setdefault(i.folder_glider, []).append(i)
    return by


def key_of(dives: list[Input], hashes: dict, profile_sha: str, speed_source: str, version: str) -> str:
    """The key a glider's calibration is made under (an unreadable dive's hash counts as its error)."""
    text = json.dumps({"dives": [[i.rel, str(hashes[i.rel])] for i in dives], "profile": profile_sha,
                       "speed_source": speed_source, "version": version}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def path_of(out: Path, glider: str) -> Path:
    return out / CAL_DIR / f"{glider}.json"


def load(out: Path, glider: str, key: str) -> GliderCalibration | None:
    """The calibration kept for ``glider`` when it was made under ``key``; None otherwise."""
    p = path_of(out, glider)
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or d.get("key") != key:
        return None
    return GliderCalibration(glider, key, d.get("patch"), d.get("record"))


def save(out: Path, cal: GliderCalibration) -> None:
    """Keep a calibration (atomically). One that failed is not kept: the next run tries again."""
    if cal.error is not None:
        return
    with atomic_file(path_of(out, cal.glider), "w") as fh:
        json.dump({"glider": cal.glider, "key": cal.key, "digest": cal.digest, "patch": cal.patch,
                   "record": cal.record}, fh, indent=1, sort_keys=True, default=float)


def remove_others(out: Path, keep: set[str]) -> None:
    """Remove the kept calibrations of gliders not in ``keep``."""
    d = out / CAL_DIR
    if not d.is_dir():
        return
    for p in d.glob("*.json"):
        if p.stem not in keep:
            p.unlink(missing_ok=True)


def task(glider: str, key: str, dives: list[Input], speed_source: str, quiet: bool) -> dict:
    """The executor's task that fits one glider's calibration (``calibrate``)."""
    return {"rel": f"calibration of {glider}", "key": f"cal-{key}", "glider": glider, "cal_key": key,
            "units": [[Path(i.path).stem, list(i.files)] for i in dives],
            "speed_source": speed_source, "quiet": quiet}


def calibrate(task: dict, profile: dict) -> dict:
    """Fit a glider's calibration on a worker (``gins.nav.mission.mission_calibration`` on its
    dives); never raises: a failure comes back as ``error`` (its dives then fit their own)."""
    from gins.batch.worker import captured, one_line
    from gins.nav.mission import Unit, mission_calibration

    res = {"input": task["rel"], "glider": task["glider"], "cal_key": task["cal_key"], "ok": False,
           "error": None, "patch": None, "record": None, "warnings": []}
    names: dict[str, str] = {}
    with captured(res["warnings"], task.get("quiet", True)), contextlib.ExitStack() as stack:
        try:
            units = [Unit(name, "seaglider", tuple(stack.enter_context(remote.fetched(files, False, names))))
                     for name, files in task["units"]]   # (a source given by URL: copies on this worker)
            prof, record = mission_calibration(units, profile, task["speed_source"])
            if record is not None:
                res["patch"] = {"mag": prof["mag"], "meta": prof["meta"]}
                res["record"] = json.loads(json.dumps(record, default=float))
            res["ok"] = True
        except Exception as exc:  # a damaged dive among those picked: each dive then fits its own
            res["error"] = one_line(remote.renamed(f"{type(exc).__name__}: {exc}", names))
    return res


def from_result(res: dict, key: str) -> GliderCalibration:
    """The calibration a task's result gives (a dead worker's result: an error)."""
    return GliderCalibration(res["glider"], key, res.get("patch"), res.get("record"),
                             None if res.get("ok") else (res.get("error") or "the worker died"))
