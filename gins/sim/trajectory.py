"""Smooth analytic trajectories and their exact inverse strapdown.

A trajectory is given by smooth channels (C^3 at least): heading, pitch, roll,
speed along the body x axis, and a constant current (or none). The velocity
over the ground is ``v^n = C_b^n [u, 0, 0] + current``; position follows by a
high-order integration of the geodetic kinematics. Angular rate and specific
force then follow exactly from the channels' analytic derivatives:

    omega_ib^b = omega_nb^b + C_n^b (omega_ie^n + omega_en^n)
    f^b        = C_n^b (dv^n/dt + (2 omega_ie^n + omega_en^n) x v^n - g^n)

so an error-free IMU integrated by a correct mechanization gives back the
trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gins import earth, frames


def smoothstep7(x):
    """C^3 step from 0 to 1 on [0, 1] (septic), and its derivative."""
    x = np.clip(x, 0.0, 1.0)
    s = x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)
    ds = 140 * x**3 * (1 - x) ** 3
    return s, ds


@dataclass
class Channel:
    """base + sum of smooth steps + sum of sinusoids + rate * t.

    Steps are (start [s], duration [s], change); sinusoids (amplitude, frequency [Hz], phase [rad]).
    """

    base: float = 0.0
    rate: float = 0.0
    steps: list[tuple[float, float, float]] = field(default_factory=list)
    sines: list[tuple[float, float, float]] = field(default_factory=list)

    def step(self, start: float, duration: float, change: float) -> Channel:
        if not duration > 0:
            raise ValueError(f"a step's duration must be positive, not {duration}")
        self.steps.append((float(start), float(duration), float(change)))
        return self

    def sine(self, amp: float, freq: float, phase: float = 0.0) -> Channel:
        self.sines.append((float(amp), float(freq), float(phase)))
        return self

    def value_at(self, t) -> float:
        return float(self(np.atleast_1d(np.asarray(t, float)))[0][0])

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Value and first derivative at times t [s].

        A step is evaluated only over the times it is under way: before it its term is 0, after it
        ``change`` (smoothstep7 is exactly 0 and 1 there), added in the same order as over the
        whole array, so the sums are the same bit for bit; a day-long glider mission's hundreds of
        steps over millions of samples no longer cost steps x samples (issue 14). Times that are
        not sorted take the whole array for each step."""
        t = np.asarray(t, dtype=float)
        v = np.full_like(t, self.base) + self.rate * t
        d = np.full_like(t, self.rate)
        ordered = t.ndim == 1 and bool(np.all(t[1:] >= t[:-1]))
        for t0, dur, change in self.steps:
            if not ordered:
                s, ds = smoothstep7((t - t0) / dur)
                v += change * s
                d += change * ds / dur
                continue
            # t > t0 from a; from b on, t >= t0 + 2 dur: (t - t0) / dur clips to 1 whatever its rounding
            a = int(np.searchsorted(t, t0, side="right"))
            b = max(int(np.searchsorted(t, t0 + 2.0 * dur, side="left")), a)
            s, ds = smoothstep7((t[a:b] - t0) / dur)
            v[a:b] += change * s
            v[b:] += change
            d[a:b] += change * ds / dur
        for a, f, ph in self.sines:
            w = 2 * np.pi * f
            v += a * np.sin(w * t + ph)
            d += a * w * np.cos(w * t + ph)
        return v, d


def euler_rates_to_body(pitch, roll, dheading, dpitch, droll):
    """omega_nb^b [rad/s] from marine Euler angles and their rates (C = Rz(pi/2-psi) Ry(-theta) Rx(phi))."""
    zero = np.zeros_like(pitch)
    rxT = frames.rot_x(-roll)
    ryT = frames.rot_y(pitch)  # Ry(-theta)^T
    w_a = np.stack([zero, zero, -dheading], -1)     # d(alpha)/dt about z, alpha = pi/2 - psi
    w_b = np.stack([zero, -dpitch, zero], -1)       # d(-theta)/dt about y
    w_c = np.stack([droll, zero, zero], -1)
    return (np.einsum("...ij,...jk,...k->...i", rxT, ryT, w_a)
            + np.einsum("...ij,...j->...i", rxT, w_b) + w_c)


@dataclass
class Trajectory:
    """An analytic trajectory starting at (lat0, lon0, h0) [rad, rad, m] at t = 0."""

    heading: Channel
    pitch: Channel
    roll: Channel
    speed: Channel
    lat0: float
    lon0: float
    h0: float = 0.0
    current_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    duration: float = 0.0
    aoa: float = 0.0          # rad: angle of attack at full pitch (the path is steeper than the nose)
    aoa_pitch: float = 5.0 * np.pi / 180  # rad: alpha = -aoa tanh(pitch / aoa_pitch), smooth through 0
    grid_step: float = 0.02
    _pos: object = None

    def glide_angle(self, t):
        """The path's angle to the horizontal [rad, negative descending] and its rate: the pitch
        turned away from the nose by the angle of attack, pitch + aoa tanh(pitch / aoa_pitch)."""
        th, dth = self.pitch(t)
        if self.aoa:
            x = th / self.aoa_pitch
            th, dth = th + self.aoa * np.tanh(x), dth * (1 + self.aoa / self.aoa_pitch / np.cosh(x) ** 2)
        return th, dth

    def velocity(self, t):
        """Ground velocity v^n [m/s] and its time derivative, shape (n, 3).

        The speed through the water is along the glide path, pitch - alpha, alpha the angle of attack
        (opposite in sign to the pitch: the path is steeper than the nose, diving and climbing)."""
        psi, dpsi = self.heading(t)
        th, dth = self.glide_angle(t)
        u, du = self.speed(t)
        cth, sth, cps, sps = np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
        dirn = np.stack([cth * sps, cth * cps, sth], -1)
        ddir = np.stack([-sth * dth * sps + cth * cps * dpsi, -sth * dth * cps - cth * sps * dpsi,
                         cth * dth], -1)
        v = u[:, None] * dirn + np.asarray(self.current_n)
        dv = du[:, None] * dirn + u[:, None] * ddir
        return v, dv

    def _integrate(self) -> None:
        """Position on a fine grid by Simpson quadrature of the geodetic kinematics.

        h follows from v_U alone; latitude and longitude depend on the radii of
        curvature at the (slowly changing) latitude, so the quadrature is repeated
        with the previous pass's latitude until it settles (three passes reach
        machine precision for any glider or trolley track).
        """
        step = self.grid_step
        n = int(np.ceil((self.duration + 1.0) / step)) + 1
        tg = np.arange(n) * step
        tm = tg[:-1] + step / 2
        v_g, _ = self.velocity(tg)
        v_m, _ = self.velocity(tm)

        def cumulative(fg, fm):
            return np.concatenate([[0.0], np.cumsum((fg[:-1] + 4 * fm + fg[1:]) * step / 6)])

        def to_mid(yg, fg, fm):  # value at each midpoint: quadratic rule over the half interval
            return yg[:-1] + step * (5 * fg[:-1] + 8 * fm - fg[1:]) / 24

        h_g = self.h0 + cumulative(v_g[:, 2], v_m[:, 2])
        h_m = to_mid(h_g, v_g[:, 2], v_m[:, 2])
        lat_g = np.full(n, self.lat0)
        lat_m = np.full(n - 1, self.lat0)
        for _ in range(3):
            rn_g, _ = earth.radii(lat_g)
            rn_m, _ = earth.radii(lat_m)
            f_g, f_m = v_g[:, 1] / (rn_g + h_g), v_m[:, 1] / (rn_m + h_m)
            lat_g = self.lat0 + cumulative(f_g, f_m)
            lat_m = to_mid(lat_g, f_g, f_m)
        rn_g, re_g = earth.radii(lat_g)
        rn_m, re_m = earth.radii(lat_m)
        dlon_g = v_g[:, 0] / ((re_g + h_g) * np.cos(lat_g))
        dlon_m = v_m[:, 0] / ((re_m + h_m) * np.cos(lat_m))
        lon_g = self.lon0 + cumulative(dlon_g, dlon_m)
        rates = np.stack([v_g[:, 1] / (rn_g + h_g), dlon_g, v_g[:, 2]], -1)
        self._pos = (tg, np.stack([lat_g, lon_g, h_g], -1), rates)

    def position(self, t) -> np.ndarray:
        """lat, lon [rad], h [m] at times t, shape (n, 3): cubic Hermite between grid nodes."""
        if self._pos is None:
            self._integrate()
        tg, y, dy = self._pos
        t = np.asarray(t, dtype=float)
        step = self.grid_step
        k = np.clip((t // step).astype(np.int64), 0, len(tg) - 2)
        s = ((t - tg[k]) / step)[:, None]
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        return h00 * y[k] + h10 * step * dy[k] + h01 * y[k + 1] + h11 * step * dy[k + 1]

    def attitude(self, t):
        """heading, pitch, roll [rad] (heading unwrapped) and their rates."""
        h, dh = self.heading(t)
        p, dp = self.pitch(t)
        r, dr = self.roll(t)
        return (h, p, r), (dh, dp, dr)

    def state(self, t) -> dict[str, np.ndarray]:
        """Everything at times t [s]: position, velocity, attitude, and the exact IMU."""
        t = np.asarray(t, dtype=float)
        pos = self.position(t)
        lat, h = pos[:, 0], pos[:, 2]
        (psi, th, ph), (dpsi, dth, dph) = self.attitude(t)
        v, dv = self.velocity(t)
        C = frames.euler_to_dcm(psi, th, ph)
        w_ie = earth.earth_rate_n(lat)
        w_en = earth.transport_rate_n(lat, h, v)
        w_nb_b = euler_rates_to_body(th, ph, dpsi, dth, dph)
        w_ib_b = w_nb_b + np.einsum("nji,nj->ni", C, w_ie + w_en)
        g_n = np.zeros_like(v)
        g_n[:, 2] = -earth.gravity(lat, h)
        f_n = dv + np.cross(2 * w_ie + w_en, v) - g_n
        f_b = np.einsum("nji,nj->ni", C, f_n)
        return {"t": t, "lat": lat, "lon": pos[:, 1], "alt": h, "v": v, "heading": frames.wrap_2pi(psi),
                "pitch": th, "roll": ph, "C": C, "gyro": w_ib_b, "accel": f_b,
                "speed": self.speed(t)[0]}
