"""Calibration profiles (DESIGN section 3): TOML files read by process, written by calibrate.

A profile is a nested dict; the known sections are::

    [meta]            name, kind ("truth" | "default" | "estimated"), description, provenance
    [imu]             mount (preset or 3x3), rate_hz
    [imu.gyro]        per axis [x, y, z]: T [s], K1 [rad/s*sqrt(s)], K2 [rad/s/sqrt(s)],
                      K3 [rad/s/sqrt(Hz)], bias_init [rad/s], lsb [rad/s]
    [imu.accel]       the same in m/s^2
    [mag]             mount, hard_iron_T [T], soft_iron (W, 3x3), noise_T, field_norm_T,
                      declination_deg, lsb_T
    [aiding]          measurement noise: speed_std [m/s], depth_std [m], ...

Merging keeps every section a command does not write.
"""

from __future__ import annotations

import copy
import hashlib
import os
import tomllib
from pathlib import Path

import tomli_w

from gins.errors import InputError
from gins.io.atomic import atomic_file


def load(path: str | os.PathLike) -> dict:
    """Read a profile; a clear error for a missing or malformed file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{path}: no such profile")
    try:
        with open(p, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not a valid TOML profile ({exc})") from None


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
    """Write a profile atomically (with an optional comment header)."""
    text = tomli_w.dumps(_plain(profile))
    if header:
        text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + "\n" + text
    with atomic_file(path, "w") as f:
        f.write(text)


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


def axis_values(section: dict, key: str, default=None) -> list[float]:
    """A per-axis constant as a 3-list (a scalar applies to all axes)."""
    v = section.get(key, default)
    if v is None:
        raise InputError(f"profile lacks {key!r}")
    if isinstance(v, int | float):
        return [float(v)] * 3
    if len(v) != 3:
        raise InputError(f"profile {key!r} must have 3 values (x, y, z), got {len(v)}")
    return [float(x) for x in v]
