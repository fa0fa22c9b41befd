"""WGS-84 Earth model: radii of curvature, normal gravity, Earth rate, ENU frames.

Latitudes and longitudes are in radians here; heights in metres above the ellipsoid.
``radii`` and ``gravity`` are written so that numba compiles them as they are: the
mechanization's compiled versions are these functions (one home for each formula).
"""

from __future__ import annotations

import numpy as np

A = 6378137.0                      # semi-major axis [m]
F = 1.0 / 298.257223563            # flattening
B = A * (1 - F)                    # semi-minor axis [m]
E2 = F * (2 - F)                   # first eccentricity squared
OMEGA_IE = 7.292115e-5             # Earth rotation rate [rad/s]
GM = 3.986004418e14                # gravitational constant [m^3/s^2]
GAMMA_E = 9.7803253359             # normal gravity at the equator [m/s^2]
K_SOMIGLIANA = 0.00193185265241
M_RATIO = OMEGA_IE**2 * A**2 * B / GM


def radii(lat):
    """Meridian R_N and prime-vertical R_E radii of curvature [m] at latitude lat [rad]."""
    s2 = np.sin(lat) ** 2
    w = np.sqrt(1 - E2 * s2)
    return A * (1 - E2) / w**3, A / w


def gravity(lat, h):
    """Normal gravity magnitude [m/s^2]: Somigliana with the free-air height term."""
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E * (1 + K_SOMIGLIANA * s2) / np.sqrt(1 - E2 * s2)
    return g0 * (1 - 2 / A * (1 + F + M_RATIO - 2 * F * s2) * h + 3 / A**2 * h * h)


def earth_rate_n(lat):
    """Earth rotation rate in ENU, omega_ie^n [rad/s], shape (..., 3)."""
    lat = np.asarray(lat, dtype=float)
    return np.stack([np.zeros_like(lat), OMEGA_IE * np.cos(lat), OMEGA_IE * np.sin(lat)], -1)


def transport_rate_n(lat, h, v_n):
    """Transport rate omega_en^n [rad/s] of the ENU frame for velocity v_n = [vE, vN, vU]."""
    rn, re = radii(lat)
    v_n = np.asarray(v_n, dtype=float)
    ve, vn = v_n[..., 0], v_n[..., 1]
    return np.stack([-vn / (rn + h), ve / (re + h), ve * np.tan(lat) / (re + h)], -1)


def lla_to_ecef(lat, lon, h):
    """Geodetic (rad, rad, m) to ECEF [m]."""
    _, re = radii(lat)
    cl, sl = np.cos(lat), np.sin(lat)
    return np.stack([(re + h) * cl * np.cos(lon), (re + h) * cl * np.sin(lon),
                     (re * (1 - E2) + h) * sl], -1)


def ecef_to_enu_matrix(lat0, lon0):
    """Rotation from ECEF to the ENU frame at (lat0, lon0) [rad]."""
    sl, cl = np.sin(lat0), np.cos(lat0)
    so, co = np.sin(lon0), np.cos(lon0)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def lla_to_enu(lat, lon, h, lat0, lon0, h0):
    """Geodetic positions to a local ENU frame [m] at (lat0, lon0, h0); angles in rad."""
    d = lla_to_ecef(lat, lon, h) - lla_to_ecef(lat0, lon0, h0)
    return d @ ecef_to_enu_matrix(lat0, lon0).T


def lla_difference_enu(lat, lon, h, lat_ref, lon_ref, h_ref):
    """Small position differences (lat, lon, h) - (ref) as local east, north, up [m]; element-wise."""
    rn, re = radii(lat_ref)
    dlon = (np.asarray(lon) - lon_ref + np.pi) % (2 * np.pi) - np.pi
    return np.stack([dlon * (re + h_ref) * np.cos(lat_ref), (np.asarray(lat) - lat_ref) * (rn + h_ref),
                     np.asarray(h) - h_ref], -1)
