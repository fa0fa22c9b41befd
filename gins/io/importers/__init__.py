"""Importers of vendors' glider and autopilot logs into gins streams.

What an imported log needs (``require_navigable``, the PX4 ULog and ROS bag importers' one rule):
something gins can navigate with, an ``imu`` stream (the INS filters) or an ``ahrs`` attitude with
a ``depth`` stream (the dead-reckoning filter). A file with neither is refused with one error
naming it; what else it holds (GPS fixes, odometry, a magnetometer, a barometer) aids or scores a
navigation and is no navigation by itself.
"""

from __future__ import annotations

from gins.errors import InputError


def navigable(streams) -> bool:
    """Whether a log with these streams (names with at least one sample) can be navigated by gins."""
    s = set(streams)
    return "imu" in s or {"ahrs", "depth"} <= s


def require_navigable(lg, path: str) -> None:
    """Refuse (``InputError`` naming ``path``) a log with nothing gins can navigate with."""
    have = sorted(n for n, df in lg.streams.items() if len(df))
    if not navigable(have):
        raise InputError(f"{path}: nothing gins can navigate with: no IMU (the INS filters) and no attitude with "
                         f"depth (the dead reckoning); streams found: {', '.join(have) or 'none'}")
