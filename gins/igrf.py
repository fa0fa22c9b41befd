"""IGRF evaluated as ppigrf evaluates it, to the bit, without pandas.

ppigrf (the dependency behind ``gins.geomag``) reads its coefficient file into pandas DataFrames and
interpolates them in time with ``DataFrame.interpolate(method="time")``; importing pandas is some
0.3 s of every ``gins process`` that needs the declination. This module does the same arithmetic
with numpy alone: the file parsed as ``ppigrf.read_shc`` parses it (the model epochs, whole years,
at 00:00 on 1 January), each coefficient interpolated by ``np.interp`` over the epochs in
microseconds since 1970 (what pandas' time interpolation passes to ``np.interp``: the index's
int64 values, a ``datetime64[us]`` index), and the synthesis and the geodetic conversions copied
from ppigrf 2.1.0 (MIT licence, Copyright (c) 2021 Karl Laundal; the functions ``get_legendre``,
``geod2geoc``, ``geoc2geod``, ``igrf_gc`` and ``igrf``, for one position and one date).
``tests/test_igrf.py`` holds it to ppigrf's numbers, bit for bit.

``field_nT`` returns None when the coefficient file is not what this reading expects (an epoch
that is not a whole year): ``gins.geomag`` then asks ppigrf itself.
"""

from __future__ import annotations

import datetime as dt
import functools
import importlib.util
from pathlib import Path

import numpy as np

RE = 6371.2              # km, geomagnetic reference radius (ppigrf)
# ppigrf's own literals, not gins.earth's A and E2 = F (2 - F) (0.0066943799901413165): the bits of
# ppigrf's geodetic conversion need its rounding (tests/test_igrf.py ties them to gins.earth)
WGS84_E2 = 0.00669437999014
WGS84_A = 6378.137       # km
_EPOCH = dt.datetime(1970, 1, 1)


def _shc_path() -> Path | None:
    """ppigrf's IGRF-14 coefficient file, found without importing ppigrf (which imports pandas)."""
    spec = importlib.util.find_spec("ppigrf")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / "IGRF14.shc"
    return path if path.is_file() else None


@functools.cache
def _coefficients():
    """(keys [(n, m)], epochs [us since 1970] (T,), g (T, K), h (T, K)) as ``ppigrf.read_shc`` reads
    the file (h zero for m = 0, in g's key order), or None when it cannot be read that way."""
    path = _shc_path()
    if path is None:
        return None
    header = 2
    coeff: dict[tuple[int, int], np.ndarray] = {}
    years: list[float] = []
    with open(path) as f:
        for line in f.readlines():
            if line.startswith("#"):
                continue
            if header == 2:
                header -= 1
                continue
            if header == 1:
                years = list(map(float, line.split()))
                header -= 1
                continue
            key = tuple(map(int, line.split()[:2]))
            coeff[key] = np.array(list(map(float, line.split()[2:])))
    if not years or any(y != int(y) for y in years):
        return None
    epochs = np.array([(dt.datetime(int(y), 1, 1) - _EPOCH) // dt.timedelta(microseconds=1) for y in years],
                      dtype=np.int64)
    g = {k: v for k, v in coeff.items() if k[1] >= 0}
    h = {(k[0], -k[1]): v for k, v in coeff.items() if k[1] < 0}
    keys = list(g)
    if sorted(h) != sorted(k for k in keys if k[1] > 0) or any(len(v) != len(years) for v in coeff.values()):
        return None
    zero = np.zeros(len(years))
    G = np.column_stack([g[k] for k in keys])
    H = np.column_stack([h.get(k, zero) if k[1] > 0 else zero for k in keys])
    return keys, epochs, G, H


def _at(epochs: np.ndarray, values: np.ndarray, x_us: int) -> np.ndarray:
    """(1, K) the coefficients at ``x_us``: pandas' time interpolation (``np.interp`` of each column
    over the epochs' int64 values; an epoch itself keeps its values)."""
    hit = np.flatnonzero(epochs == x_us)
    if len(hit):
        return values[hit[0]][None, :]
    x = np.array([x_us], dtype=np.int64)
    return np.array([np.interp(x, epochs, values[:, j])[0] for j in range(values.shape[1])])[None, :]


def _legendre(theta: np.ndarray, keys) -> tuple[np.ndarray, np.ndarray]:
    """Schmidt semi-normalized associated Legendre functions and their theta derivatives
    (``ppigrf.get_legendre``)."""
    n, m = np.array([k for k in keys]).T
    nmax, mmax = np.max(n), np.max(m)
    theta = theta.flatten()[:, np.newaxis]
    theta_rad = np.radians(theta)
    P = {}
    dP = {}
    sinth = np.sin(theta_rad)
    costh = np.cos(theta_rad)
    S = {(0, 0): 1.0}
    for n in range(nmax + 1):
        for m in range(nmax + 1):
            P[n, m] = np.zeros_like(theta, dtype=np.float64)
            dP[n, m] = np.zeros_like(theta, dtype=np.float64)
    P[0, 0] = np.ones_like(theta, dtype=np.float64)
    for n in range(1, nmax + 1):
        for m in range(0, min([n + 1, mmax + 1])):
            if n == m:
                P[n, n] = sinth * P[n - 1, m - 1]
                dP[n, n] = sinth * dP[n - 1, m - 1] + costh * P[n - 1, n - 1]
            elif n == 1:
                P[n, m] = costh * P[n - 1, m]
                dP[n, m] = costh * dP[n - 1, m] - sinth * P[n - 1, m]
            else:
                Knm = ((n - 1) ** 2 - m ** 2) / ((2 * n - 1) * (2 * n - 3))
                P[n, m] = costh * P[n - 1, m] - Knm * P[n - 2, m]
                dP[n, m] = costh * dP[n - 1, m] - sinth * P[n - 1, m] - Knm * dP[n - 2, m]
            if m == 0:
                S[n, 0] = S[n - 1, 0] * (2.0 * n - 1) / n
            else:
                S[n, m] = S[n, m - 1] * np.sqrt((n - m + 1) * (int(m == 1) + 1.0) / (n + m))
    for n in range(1, nmax + 1):
        for m in range(0, min([n + 1, mmax + 1])):
            P[n, m] *= S[n, m]
            dP[n, m] *= S[n, m]
    return np.hstack(tuple(P[key] for key in keys)), np.hstack(tuple(dP[key] for key in keys))


def _geod2geoc(gdlat, height):
    """Colatitude [deg] and radius [km] of a geodetic latitude [deg] and height [km] (``ppigrf.geod2geoc``)."""
    a = WGS84_A
    b = a * np.sqrt(1 - WGS84_E2)
    gdlat_rad = np.radians(gdlat)
    sin_alpha_2 = np.sin(gdlat_rad) ** 2
    cos_alpha_2 = np.cos(gdlat_rad) ** 2
    tmp = height * np.sqrt(a**2 * cos_alpha_2 + b**2 * sin_alpha_2)
    beta = np.arctan((tmp + b**2) / (tmp + a**2) * np.tan(gdlat_rad))
    theta = np.pi / 2 - beta
    r = np.sqrt(height**2 + 2 * tmp + a**2 * (1 - (1 - (b / a) ** 4) * sin_alpha_2) / (1 - (1 - (b / a) ** 2)
                                                                                       * sin_alpha_2))
    return np.degrees(theta), r


def _geoc2geod(theta, r, B_th, B_r):
    """Geodetic north and up components of a geocentric field (``ppigrf.geoc2geod``)."""
    a = WGS84_A
    b = a * np.sqrt(1 - WGS84_E2)
    E2 = 1. - (b / a) ** 2
    E4 = E2 * E2
    E6 = E4 * E2
    E8 = E4 * E4
    A21 = (512. * E2 + 128. * E4 + 60. * E6 + 35. * E8) / 1024.
    A22 = (E6 + E8) / 32.
    A23 = -3. * (4. * E6 + 3. * E8) / 256.
    A41 = -(64. * E4 + 48. * E6 + 35. * E8) / 1024.
    A42 = (4. * E4 + 2. * E6 + E8) / 16.
    A43 = 15. * E8 / 256.
    A44 = -E8 / 16.
    A61 = 3. * (4. * E6 + 5. * E8) / 1024.
    A62 = -3. * (E6 + E8) / 32.
    A63 = 35. * (4. * E6 + 3. * E8) / 768.
    A81 = -5. * E8 / 2048.
    A82 = 64. * E8 / 2048.
    A83 = -252. * E8 / 2048.
    A84 = 320. * E8 / 2048.
    GCLAT = (90 - theta)
    SCL = np.sin(np.radians(GCLAT))
    RI = a / r
    A2 = RI * (A21 + RI * (A22 + RI * A23))
    A4 = RI * (A41 + RI * (A42 + RI * (A43 + RI * A44)))
    A6 = RI * (A61 + RI * (A62 + RI * A63))
    A8 = RI * (A81 + RI * (A82 + RI * (A83 + RI * A84)))
    CCL = np.sqrt(1 - SCL**2)
    S2CL = 2. * SCL * CCL
    C2CL = 2. * CCL * CCL - 1.
    S4CL = 2. * S2CL * C2CL
    C4CL = 2. * C2CL * C2CL - 1.
    S8CL = 2. * S4CL * C4CL
    S6CL = S2CL * C4CL + C2CL * S4CL
    DLTCL = S2CL * A2 + S4CL * A4 + S6CL * A6 + S8CL * A8
    gdlat = DLTCL + np.radians(GCLAT)
    theta_rad = np.radians(theta)
    psi = np.sin(gdlat) * np.sin(theta_rad) - np.cos(gdlat) * np.cos(theta_rad)
    Bn = -np.cos(psi) * B_th - np.sin(psi) * B_r
    Bu = -np.sin(psi) * B_th + np.cos(psi) * B_r
    return Bn, Bu


def field_nT(lon_deg: float, lat_deg: float, h_km: float, date: dt.datetime) -> tuple | None:
    """(Be, Bn, Bu) [nT], each an array (1, 1), as ``ppigrf.igrf(lon, lat, h, date)`` returns them,
    at a geodetic position and a date (degrees 1 to 13); None when the coefficients cannot be read
    here (see the module docstring)."""
    co = _coefficients()
    if co is None:
        return None
    keys, epochs, Gt, Ht = co
    lon, lat, h = (np.array([float(v)]) for v in (lon_deg, lat_deg, h_km))
    theta, r = _geod2geoc(lat, h)
    phi = lon
    x_us = (date - _EPOCH) // dt.timedelta(microseconds=1)
    g, hh = _at(epochs, Gt, x_us), _at(epochs, Ht, x_us)
    r, theta, phi = (v.flatten().reshape((-1, 1)) for v in (r, theta, phi))
    n, m = np.array([k for k in keys]).T
    n, m = n.reshape((1, -1)), m.reshape((1, -1))
    P, dP = _legendre(theta, keys)
    phi_rad = np.radians(phi)
    cosmphi = np.cos(phi_rad * m)
    sinmphi = np.sin(phi_rad * m)
    nn, mm = np.tile(n, 2), np.tile(m, 2)
    N_map = ((nn >= 1) & (nn <= 13)).astype(int)
    gh = np.hstack((g, hh)).T
    G = N_map * (RE / r) ** (nn + 2) * (nn + 1) * np.hstack((P * cosmphi, P * sinmphi))
    Br = G.dot(gh).T
    G = - N_map * (RE / r) ** (nn + 1) * np.hstack((dP * cosmphi, dP * sinmphi)) * RE / r
    Btheta = G.dot(gh).T
    G = - N_map * (RE / r) ** (nn + 1) * mm * np.hstack((-P * sinmphi, P * cosmphi)) \
        * RE / r / np.sin(np.radians(theta))
    Bphi = G.dot(gh).T
    Bn, Bu = _geoc2geod(theta.flatten(), r.flatten(), Btheta, Br)
    return Bphi.reshape((1, 1)), Bn.reshape((1, 1)), Bu.reshape((1, 1))
