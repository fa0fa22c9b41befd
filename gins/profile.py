"""Calibration profiles (docs/profiles.md): TOML files read by every command, written by calibrate.

A profile is a nested dict; ``SCHEMA`` below is the one description of its keys,
their units and the values they accept (README "Profiles" lists it). ``load``
checks every known key and refuses a bad value in one line naming the file, the
key and the value (``calibration/x.toml: imu.gyro.K3 = -1.0: must be positive``);
an unknown key is warned about, not refused. Every section is optional at load:
the command that needs one says so.

Per-axis constants take a list [x, y, z] or one number for all three axes.
Merging keeps every section a command does not write.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import logging
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from gins.errors import InputError
from gins.io.atomic import atomic_file

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Key:
    """One profile key: its kind, the values it accepts, its unit and meaning.

    kind: "number", "axes" (a number or [x, y, z]), "vector3", "spd3" (a symmetric
    positive-definite 3x3 matrix), "mount" (a preset name or a 3x3 rotation), "string".
    check: "positive" (> 0), "nonneg" (>= 0) or "finite" (any finite number).
    upper: the largest magnitude a sensor or vehicle could have (a typo or a damaged file beyond it).
    """

    kind: str
    unit: str
    doc: str
    check: str = "finite"
    upper: float | None = None


_IMU_SENSOR = {
    "T": Key("axes", "s", "Gauss-Markov correlation time", "positive"),
    "K1": Key("axes", "u*sqrt(s)", "Gauss-Markov strength; steady-state sigma K1/sqrt(2T)", "nonneg"),
    "K2": Key("axes", "u/sqrt(s)", "bias random walk", "nonneg"),
    "K3": Key("axes", "u/sqrt(Hz)", "white noise density (angle / velocity random walk)", "positive"),
    "bias_init": Key("axes", "u", "true turn-on bias (simulator)"),
    "bias_init_std": Key("axes", "u", "filter prior 1-sigma of the turn-on bias", "nonneg"),
    "lsb": Key("axes", "u", "quantization step (0: none)", "nonneg"),
}

SCHEMA: dict[str, dict[str, Key]] = {
    "meta": {
        "name": Key("string", "-", "profile name"),
        "kind": Key("string", "-", '"truth", "default" or "estimated"'),
        "description": Key("string", "-", "free text"),
        "units": Key("string", "-", "free text on the units used"),
    },
    "imu": {
        "mount": Key("mount", "-", 'sensor-to-body rotation: preset ("flu", "frd", ...) or 3x3 matrix'),
        "rate_hz": Key("number", "Hz", "nominal sample rate (recorded; the tools use the log's stamps)", "positive"),
    },
    # u = rad/s for the gyro, m/s^2 for the accelerometer
    "imu.gyro": _IMU_SENSOR,
    "imu.accel": _IMU_SENSOR,
    "mag": {
        "mount": Key("mount", "-", "sensor-to-body rotation: preset or 3x3 matrix"),
        "hard_iron_T": Key("vector3", "T", "hard-iron offset b of h = W (m - b)"),
        "hard_iron_counts": Key("vector3", "counts", "hard-iron offset for a magnetometer in counts"),
        "soft_iron": Key("spd3", "-", "soft-iron matrix W (symmetric positive definite)"),
        "noise_T": Key("number", "T", "white noise std per axis", "positive"),
        "field_norm_T": Key("number", "T", "local field norm F", "positive"),
        "declination_deg": Key("number", "deg", "magnetic declination, east positive (any sign)"),
        "lsb_T": Key("number", "T", "quantization step (0: none)", "nonneg"),
        "model": Key("string", "-", 'fitted model: "symmetric", "diagonal" or "hard-iron"'),
        "input_units": Key("string", "-", '"T" or "counts"'),
        "norm_residual_pct": Key("number", "%", "std of abs(h)/F - 1 of the fit", "nonneg"),
        "field_error_T": Key("number", "T", "rms error of the calibrated field from the fit's parameter "
                             "covariance (the heading bias prior: over the horizontal field)", "nonneg"),
        "mount_yaw_std_deg": Key("number", "deg", "the mount's yaw error about the body z axis, in the heading "
                                 "bias's prior (default 0; a calibration cannot see it)", "nonneg"),
    },
    "aiding": {
        "heading_std_deg": Key("number", "deg", "magnetic heading measurement noise", "positive"),
        "speed_std": Key("number", "m/s", "speed-through-water measurement noise", "positive"),
        "depth_std": Key("number", "m", "depth measurement noise", "positive"),
        "tilt_dynamic_std": Key("number", "m/s^2", "specific force beyond gravity in the tilt update where the speed "
                                "log does not compensate the vehicle's acceleration (and everywhere, when given)",
                                "positive"),
        "tilt_model_std": Key("axes", "m/s^2", "the tilt update's allowance where the speed log compensates the "
                              "vehicle's acceleration, one or per body axis (default per filter kind)", "positive"),
        "tilt_max_rate_deg_s": Key("number", "deg/s", "no tilt update while rotating faster (default 30)", "positive"),
        "tilt_hold_s": Key("number", "s", "nor this long before and after (default 0.5)", "nonneg"),
        "gps_std": Key("number", "m", "GPS horizontal position noise", "positive"),
        "current_rw": Key("number", "m/s/sqrt(s)", "water current random walk", "nonneg"),
        "current_std": Key("number", "m/s", "water current prior std", "nonneg"),
        "speed_scale_std": Key("number", "-", "speed scale-factor prior std", "nonneg"),
        "speed_scale_rw": Key("number", "1/sqrt(s)", "speed scale-factor random walk", "nonneg"),
        "heading_bias_std_deg": Key("number", "deg", "heading bias (systematic) prior std, the whole of it "
                                    "(default: from [mag] field_error_T, or 1 for dead reckoning, with "
                                    "declination_std_deg and mount_yaw_std_deg)",
                                    "nonneg"),
        "declination_std_deg": Key("number", "deg", "the field model's declination error, in the heading bias's "
                                   "prior (default 0; a main-field model: a few tenths of a degree at mid latitudes)",
                                   "nonneg"),
        "pitch_std_deg": Key("number", "deg", "pitch measurement noise (dr: the solution's pitch_std; default 0.5)",
                             "positive"),
        "roll_std_deg": Key("number", "deg", "roll measurement noise (dr: the solution's roll_std; default 0.5)",
                            "positive"),
        "surface_drift_std": Key("number", "m/s", "surface drift prior std (dead reckoning)", "nonneg"),
        "surface_drift_rw": Key("number", "m/s/sqrt(s)", "surface drift random walk (dead reckoning)", "nonneg"),
        "heading_bias_rw_deg": Key("number", "deg/sqrt(s)", "heading bias random walk (INS: default 0; dead "
                                   "reckoning: default 1e-3)", "nonneg"),
        "gps_correlation_s": Key("number", "s", "correlation time of the GPS errors (fix variance x 2 tau/dt)",
                                 "nonneg"),
        "direction_std_deg": Key("number", "deg", "water-relative direction noise (sideslip, angle-of-attack "
                                 "error) of the DR velocity", "nonneg"),
        "aoa_std_deg": Key("number", "deg", "prior std of an estimated angle of attack", "positive"),
        "aoa_rw_deg": Key("number", "deg/sqrt(s)", "random walk of an estimated angle of attack", "nonneg"),
    },
    # the compensated tilt's allowance per filter kind: what that filter's own model leaves out
    # (gins calibrate aiding --filter KIND writes its kind's)
    "aiding.tilt_model_std_by_filter": {
        k: Key("axes", "m/s^2", f"the tilt allowance where the speed log compensates the vehicle's acceleration, "
               f"one or per body axis, for the {k} filter (before [aiding] tilt_model_std)", "positive", 100.0)
        for k in ("ekf-rk4", "ekf", "kf-rk4")
    },
    "flight": {
        "aoa_deg": Key("number", "deg", "angle of attack (any sign)"),
        "aoa_std_deg": Key("number", "deg", "uncertainty of the angle of attack (flight model)", "nonneg"),
        "hd_s": Key("number", "-", "drag's dynamic-pressure exponent (Seaglider hd_s, -0.25)"),
        "hd_a": Key("number", "1/deg", "hydrodynamic lift coefficient (Seaglider hd_a)"),
        "hd_b": Key("number", "Pa^(-1/4)", "hydrodynamic drag coefficient (Seaglider hd_b)"),
        "hd_c": Key("number", "1/deg^2", "induced drag coefficient (Seaglider hd_c)"),
        "rho0": Key("number", "kg/m^3", "reference sea-water density", "positive"),
        "depth_rate_window_s": Key("number", "s", "smoothing window of the depth rate", "positive"),
        "min_pitch_deg": Key("number", "deg", "below this pitch magnitude the flight model is not used", "nonneg"),
    },
}
# the largest plausible magnitude of each number (gyro and accelerometer share the IMU keys: the
# bound is the looser of the two); a value beyond is a typo or damage, refused by key and value
UPPER = {
    "imu": {"rate_hz": 1e5},
    "imu.gyro": {"T": 1e8, "K1": 1e2, "K2": 1e2, "K3": 1e2, "bias_init": 1e3, "bias_init_std": 1e3, "lsb": 1e2},
    "imu.accel": {"T": 1e8, "K1": 1e2, "K2": 1e2, "K3": 1e2, "bias_init": 1e3, "bias_init_std": 1e3, "lsb": 1e2},
    "mag": {"hard_iron_T": 1e-2, "hard_iron_counts": 1e9, "noise_T": 1e-3, "field_norm_T": 1e-3,
            "declination_deg": 180.0, "lsb_T": 1e-3, "norm_residual_pct": 100.0,
            "field_error_T": 1e-3, "mount_yaw_std_deg": 45.0},
    "aiding": {"heading_std_deg": 180.0, "speed_std": 10.0, "depth_std": 1e3, "tilt_dynamic_std": 100.0,
               "tilt_model_std": 100.0, "tilt_max_rate_deg_s": 1e5, "tilt_hold_s": 3600.0,
               "gps_std": 1e5, "current_rw": 1.0, "current_std": 10.0, "speed_scale_std": 1.0, "speed_scale_rw": 1.0,
               "heading_bias_std_deg": 180.0, "declination_std_deg": 45.0,
               "pitch_std_deg": 90.0, "roll_std_deg": 90.0, "surface_drift_std": 10.0,
               "surface_drift_rw": 1.0, "heading_bias_rw_deg": 10.0, "gps_correlation_s": 1e6,
               "direction_std_deg": 90.0, "aoa_std_deg": 45.0, "aoa_rw_deg": 10.0},
    "flight": {"aoa_deg": 45.0, "aoa_std_deg": 45.0, "hd_s": 10.0,
               "hd_a": 1e3, "hd_b": 1e3, "hd_c": 1e3, "rho0": 2000.0, "depth_rate_window_s": 3600.0,
               "min_pitch_deg": 90.0},
}
for _sec, _bounds in UPPER.items():
    for _k, _u in _bounds.items():
        if _k in SCHEMA[_sec]:
            SCHEMA[_sec][_k] = dataclasses.replace(SCHEMA[_sec][_k], upper=_u)

# sections whose content is free (recorded, not read by the tools)
FREE_SECTIONS = ("provenance",)

_RULE_TEXT = {"positive": "must be positive", "nonneg": "must not be negative", "finite": "must be a finite number"}


def load(path: str | os.PathLike) -> dict:
    """Read and validate a profile; a clear one-line error for a missing, malformed or invalid file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{path}: no such profile")
    try:
        with open(p, "rb") as f:
            prof = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not a valid TOML profile ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a valid TOML profile (not UTF-8 text)") from None
    except ValueError as exc:   # tomllib's int() of an integer of more than 4,300 digits
        raise InputError(f"{path}: not a valid TOML profile ({exc})") from None
    validate(prof, str(path))
    return prof


def validate(prof: dict, source: str = "profile") -> list[str]:
    """Check every known key of a profile; raise InputError on the first bad value.

    Returns the unknown keys (each also logged as a warning).
    """
    unknown: list[str] = []
    _walk(prof, "", source, unknown)
    for k in unknown:
        log.warning("%s: unknown profile key %s (ignored)", source, k)
    return unknown


def _walk(d: dict, prefix: str, source: str, unknown: list[str]) -> None:
    section = SCHEMA.get(prefix[:-1]) if prefix else None
    for k, v in d.items():
        dotted = f"{prefix}{k}"
        if dotted in FREE_SECTIONS or any(dotted.startswith(f + ".") for f in FREE_SECTIONS):
            continue
        if section is not None and k in section:
            _check(section[k], v, dotted, source)
        elif dotted in SCHEMA or any(s.startswith(dotted + ".") for s in SCHEMA):
            if not isinstance(v, dict):
                raise InputError(f"{source}: {dotted} = {show_value(v)}: must be a table [{dotted}]")
            _walk(v, dotted + ".", source, unknown)
        else:
            unknown.append(f"[{dotted}]" if isinstance(v, dict) else dotted)


def show_value(v) -> str:
    """A value as it would read in TOML (for messages)."""
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"')[:60] + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, list):
        s = "[" + ", ".join(show_value(x) for x in v[:6]) + (", ..." if len(v) > 6 else "") + "]"
        return s
    if isinstance(v, dict):
        return "{...}"
    s = str(v)
    return s if len(s) <= 30 else f"{s[:12]}... ({len(s.lstrip('-'))} digits)"


def _number(v, key: Key, dotted: str, source: str, shown=None) -> float:
    bad = f"{source}: {dotted} = {show_value(v if shown is None else shown)}"
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputError(f"{bad}: must be a number [{key.unit}]")
    try:
        x = float(v)
    except OverflowError:   # an integer beyond a float's range (TOML's are not bounded by tomllib)
        x = math.inf
    if not math.isfinite(x):
        raise InputError(f"{bad}: must be a finite number")
    if key.check == "positive" and not x > 0:
        raise InputError(f"{bad}: {_RULE_TEXT['positive']}")
    if key.check == "nonneg" and x < 0:
        raise InputError(f"{bad}: {_RULE_TEXT['nonneg']}")
    if key.upper is not None and abs(x) > key.upper:
        raise InputError(f"{bad}: implausible, at most {key.upper:g} [{key.unit}] in magnitude")
    return x


def _check(key: Key, v, dotted: str, source: str) -> None:
    bad = f"{source}: {dotted} = {show_value(v)}"
    if key.kind == "string":
        if not isinstance(v, str):
            raise InputError(f"{bad}: must be a string")
    elif key.kind == "number":
        _number(v, key, dotted, source)
    elif key.kind in ("axes", "vector3"):
        if key.kind == "axes" and not isinstance(v, list):
            _number(v, key, dotted, source)
            return
        if not isinstance(v, list):
            raise InputError(f"{bad}: must be 3 numbers [x, y, z] [{key.unit}]")
        if len(v) != 3:
            raise InputError(f"{bad}: must have 3 values (x, y, z), got {len(v)}")
        for x in v:
            _number(x, key, dotted, source, shown=v)
    elif key.kind in ("spd3", "mount"):
        if key.kind == "mount" and isinstance(v, str):
            from gins import frames

            try:
                frames.mount_matrix(v)
            except ValueError as exc:
                raise InputError(f"{bad}: {exc}") from None
            return
        M = _matrix3(v, key, dotted, source)
        if key.kind == "mount":
            from gins import frames

            try:
                frames.mount_matrix(M)
            except ValueError as exc:
                raise InputError(f"{bad}: {exc}") from None
            return
        import numpy as np

        A = np.array(M)
        if not np.allclose(A, A.T, rtol=0, atol=1e-9 * max(np.abs(A).max(), 1e-300)):
            raise InputError(f"{bad}: must be symmetric")
        if np.linalg.eigvalsh(A).min() <= 0:
            raise InputError(f"{bad}: must be positive definite")


def _matrix3(v, key: Key, dotted: str, source: str) -> list[list[float]]:
    bad = f"{source}: {dotted} = {show_value(v)}"
    if not (isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) and len(r) == 3 for r in v)):
        raise InputError(f"{bad}: must be a 3x3 matrix (3 rows of 3 numbers)")
    return [[_number(x, Key("number", key.unit, key.doc), dotted, source, shown=v) for x in r] for r in v]


def schema_table() -> str:
    """The schema as Markdown (README "Profiles")."""
    lines = ["| key | unit | accepts | meaning |", "| --- | --- | --- | --- |"]
    kinds = {"axes": "[x, y, z] or one number", "vector3": "[x, y, z]", "spd3": "3x3, symmetric positive definite",
             "mount": "preset or 3x3 rotation", "string": "text", "number": "number"}
    rule = {"positive": "> 0", "nonneg": ">= 0", "finite": "finite"}
    for sec, keys in SCHEMA.items():
        for k, key in keys.items():
            acc = kinds[key.kind] + (f", {rule[key.check]}" if key.kind in ("axes", "vector3", "number") else "")
            acc += f", magnitude <= {key.upper:g}" if key.upper is not None else ""
            lines.append(f"| `{sec}.{k}` | {key.unit} | {acc} | {key.doc} |")
    return "\n".join(lines)


def merge(base: dict, update: dict) -> dict:
    """Deep merge: ``update``'s values win, other keys of ``base`` are kept."""
    out = copy.deepcopy(base)
    for k, v in update.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def save(profile: dict, path: str | os.PathLike, header: str = "") -> None:
    """Write a profile atomically (with an optional comment header); it must pass ``validate``."""
    plain = _plain(profile)
    _walk(plain, "", str(path), [])
    text = with_units(tomli_w.dumps(plain))
    if header:
        text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + "\n" + text
    with atomic_file(path, "w") as f:
        f.write(text)


SENSOR_UNIT = {"imu.gyro": "rad/s", "imu.accel": "m/s^2"}


def with_units(text: str) -> str:
    """TOML text with a comment line before each schema key: its unit and meaning."""
    out, section = [], ""
    for line in text.splitlines():
        head = line.strip()
        if head.startswith("[") and head.endswith("]") and not head.startswith("[["):
            section = head.strip("[]").strip()
        elif " = " in line and not line.startswith((" ", "\t")):
            key = SCHEMA.get(section, {}).get(line.split(" = ", 1)[0].strip())
            if key is not None:
                unit = key.unit
                if section in SENSOR_UNIT and unit.startswith("u"):   # u: the sensor's own unit
                    unit = SENSOR_UNIT[section] + unit[1:]
                out.append(f"# {line.split(' = ', 1)[0].strip()} [{unit}]: {key.doc}")
        out.append(line)
    return "\n".join(out) + ("\n" if text.endswith("\n") else "")


def digest(profile: dict) -> str:
    """A short content hash, recorded in outputs' provenance."""
    return hashlib.sha256(tomli_w.dumps(_plain(profile)).encode()).hexdigest()[:16]


def _plain(o):
    import numpy as np

    if isinstance(o, dict):
        return {str(k): _plain(v) for k, v in o.items() if v is not None}
    if isinstance(o, list | tuple):
        return [_plain(v) for v in o]
    if isinstance(o, np.ndarray):
        return _plain(o.tolist())
    if isinstance(o, np.generic):
        return o.item()
    return o


def axis_values(section: dict, key: str, default=None, where: str = "") -> list[float]:
    """A per-axis constant as a 3-list (a scalar applies to all axes); ``where`` names the section
    in an error (e.g. "imu.gyro")."""
    name = f"{where}.{key}" if where else key
    v = section.get(key, default)
    if v is None:
        raise InputError(f"profile lacks {name} (the [{where or 'section'}] table needs it)")
    if isinstance(v, int | float):
        return [float(v)] * 3
    if len(v) != 3:
        raise InputError(f"profile {name} must have 3 values (x, y, z), got {len(v)}")
    return [float(x) for x in v]
