"""Unit conversions used at the edges (CLI, reports, profiles): the one home of units.

Inside the code everything is SI: m, m/s, m/s^2, rad, rad/s, tesla, s, Pa.
"""

from __future__ import annotations

import numpy as np

DEG = np.pi / 180.0            # rad per degree
HOUR = 3600.0                  # s per hour
G0 = 9.80665                   # standard gravity [m/s^2], for "g" and "ug" units
P_ATM = 101325.0               # standard atmosphere [Pa]
RHO_SEAWATER = 1025.0          # nominal sea-water density [kg/m^3]
NS = 1_000_000_000             # nanoseconds per second
TESLA_PER_GAUSS = 1e-4         # a magnetometer in gauss (PX4) -> tesla


def pressure_to_depth(p, p_atm: float = P_ATM, rho: float = RHO_SEAWATER, g: float = G0):
    """Depth [m, positive down] from absolute pressure [Pa] (hydrostatic)."""
    return (np.asarray(p, dtype=float) - p_atm) / (rho * g)


def depth_to_pressure(depth, p_atm: float = P_ATM, rho: float = RHO_SEAWATER, g: float = G0):
    """Absolute pressure [Pa] at a depth [m, positive down] (hydrostatic)."""
    return p_atm + np.asarray(depth, dtype=float) * rho * g


# Datasheet units of the noise constants, as (factor from SI, label).
GYRO_ARW = (1 / DEG * np.sqrt(HOUR), "deg/sqrt(h)")      # rad/s/sqrt(Hz) -> deg/sqrt(h)
GYRO_BIAS = (1 / DEG * HOUR, "deg/h")                    # rad/s -> deg/h
GYRO_RRW = (1 / DEG * HOUR * np.sqrt(HOUR), "deg/h/sqrt(h)")  # rad/s^2/sqrt(Hz)
ACCEL_VRW = (np.sqrt(HOUR), "m/s/sqrt(h)")               # m/s^2/sqrt(Hz) -> m/s/sqrt(h)
ACCEL_BIAS = (1e6 / G0, "ug")                            # m/s^2 -> micro-g
ACCEL_RRW = (np.sqrt(HOUR), "m/s^2/sqrt(h)")            # m/s^3/sqrt(Hz) -> m/s^2/sqrt(h)


def seconds_to_ns(t) -> np.ndarray:
    """float seconds -> int64 nanoseconds (rounded)."""
    return np.round(np.asarray(t, dtype=float) * NS).astype(np.int64)
