"""Initial alignment: coarse levelling from the mean specific force, heading from the magnetometer."""

from __future__ import annotations

import numpy as np

from gins import frames
from gins.errors import InputError


def coarse_level(accel: np.ndarray) -> tuple[float, float]:
    """Pitch and roll [rad] from the mean specific force of a (nearly) static window."""
    f = np.nanmean(accel, axis=0)
    if not np.all(np.isfinite(f)) or np.linalg.norm(f) < 1.0:
        raise InputError("initial alignment: no usable specific force in the first seconds")
    p, r = frames.level_from_specific_force(f)
    return float(p), float(r)


def circular_mean(angles: np.ndarray) -> float:
    a = angles[np.isfinite(angles)]
    if a.size == 0:
        raise InputError("initial alignment: no magnetometer heading in the first seconds; give --init-heading")
    return float(np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a))) % (2 * np.pi))
