"""The scenarios (docs/simulation.md#scenarios): trajectories and what each log carries."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gins.sim.trajectory import Channel, Trajectory, smoothstep7

DEG = np.pi / 180


@dataclass
class Scenario:
    """A trajectory and the sensor suite that observes it.

    rates: {stream: Hz} of the aiding streams (the IMU rate is separate);
    gps_when: "always" or "surface" (only while depth < 0.3 m);
    has_imu: False for a vehicle without one (no imu streams; imu_rate is then the truth's rate);
    clock_delays: the streams' default clock delays [s] (None: the simulator's defaults).
    """

    name: str
    trajectory: Trajectory
    rates: dict[str, float]
    imu_rate: float
    ahrs_rms_deg: tuple[float, float] = (0.7, 0.4)   # heading, pitch/roll (paper Table 1, dynamic)
    gps_h_rms: float = 0.25                          # m, horizontal (Table 2, DGPS post-processed)
    gps_v_rms: float = 0.5
    gps_when: str = "always"
    has_depth: bool = False
    has_imu: bool = True
    clock_delays: dict[str, float] | None = None
    notes: list[str] = field(default_factory=list)


SCENARIOS = ["static-bench", "mag-tumble", "mag-glider", "trolley-line", "trolley-rect",
             "glider-sawtooth", "glider-noimu"]
GLIDERS = ("glider-sawtooth", "glider-noimu")

DEFAULT_DURATION = {"static-bench": 7200.0, "mag-tumble": 600.0, "mag-glider": 1800.0,
                    "trolley-line": 300.0, "trolley-rect": 330.0, "glider-sawtooth": 3600.0,
                    "glider-noimu": 11000.0}
# glider-noimu has no IMU: its "IMU rate" is the truth's rate
DEFAULT_IMU_RATE = {"static-bench": 100.0, "mag-tumble": 100.0, "mag-glider": 10.0,
                    "trolley-line": 1.0, "trolley-rect": 1.0, "glider-sawtooth": 10.0, "glider-noimu": 1.0}
DEFAULT_START = {"glider-sawtooth": (15.0, 88.0), "mag-glider": (15.0, 88.0), "glider-noimu": (15.0, 88.0)}
DEFAULT_AOA_DEG = {"glider-sawtooth": 0.0, "glider-noimu": 3.0}
NOIMU_ATTITUDE_S = 4.0          # ahrs and depth sample interval of glider-noimu [s]
NOIMU_GPS_S = 60.0              # its fixes at the surface: one a minute, 5 per 300 s surfacing
NOIMU_AHRS_RMS_DEG = (0.7, 0.2)  # a glider compass (heading), its tilt sensor (pitch, roll)
DEFAULT_LATLON = (45.78, 126.68)   # Harbin, where the paper's trolley ran


def _static(lat, lon, duration, rate):
    traj = Trajectory(Channel(30 * DEG), Channel(0.5 * DEG), Channel(-0.3 * DEG), Channel(0.0),
                      lat, lon, 150.0, duration=duration)
    return Scenario("static-bench", traj, {}, rate, ahrs_rms_deg=(0.2, 0.04))


def _tumble(lat, lon, duration, rate, glider: bool):
    if glider:
        # full heading circles, pitch within +-30 deg, roll within +-20 deg
        heading = Channel(0.0, rate=2 * np.pi / 120).sine(0.6, 1 / 97)
        pitch = Channel(0.0).sine(22 * DEG, 1 / 41).sine(7 * DEG, 1 / 13.7)
        roll = Channel(0.0).sine(14 * DEG, 1 / 29).sine(5 * DEG, 1 / 9.3)
        rates = {"mag": 10.0, "ahrs": 10.0}
    else:
        # turned by hand through the sphere: incommensurate tones, |pitch| < 80 deg
        heading = Channel(0.0, rate=2 * np.pi / 37).sine(1.5, 1 / 23)
        pitch = Channel(0.0).sine(55 * DEG, 1 / 31).sine(24 * DEG, 1 / 11.3)
        roll = Channel(0.0, rate=2 * np.pi / 53).sine(2.0, 1 / 17.9)
        rates = {"mag": 50.0, "ahrs": 50.0}
    traj = Trajectory(heading, pitch, roll, Channel(0.0), lat, lon, 10.0, duration=duration)
    return Scenario("mag-glider" if glider else "mag-tumble", traj, rates, rate, ahrs_rms_deg=(0.2, 0.04))


def _trolley(lat, lon, duration, rate, rect: bool):
    u0 = 0.5
    t_static, t_acc = 30.0, 10.0
    speed = Channel(0.0).step(t_static, t_acc, u0)
    heading = Channel(30 * DEG)
    # gentle road undulation of the trolley's attitude
    pitch = Channel(0.0).sine(0.4 * DEG, 1 / 23.0).sine(0.15 * DEG, 1 / 7.1, 1.0)
    roll = Channel(0.0).sine(0.3 * DEG, 1 / 17.0, 0.5).sine(0.1 * DEG, 1 / 5.3, 2.0)
    t_end = duration - 15.0
    speed.step(t_end - t_acc, t_acc, -u0)
    notes = []
    if rect:
        legs = [40.0, 25.0]
        t_turn = 12.0
        t = t_static + t_acc / 2 + legs[0] / u0
        k = 1
        while t + t_turn < t_end - t_acc:
            heading.step(t - t_turn / 2, t_turn, 90 * DEG)   # right turns (clockwise)
            t += legs[k % 2] / u0
            k += 1
        notes.append(f"rectangle {legs[0]:.0f} m x {legs[1]:.0f} m, right turns of 90 deg in {t_turn:.0f} s")
    traj = Trajectory(heading, pitch, roll, speed, lat, lon, 150.0, duration=duration)
    # the paper's sample time, 1 s, for every aiding sensor whatever the IMU rate
    rates = {"mag": 1.0, "ahrs": 1.0, "gps": 1.0, "speed": 1.0}
    return Scenario("trolley-rect" if rect else "trolley-line", traj, rates, rate, notes=notes)


def glider_plan(duration: float, depth_max: float = 200.0, u: float = 0.3, glide_deg: float = 26.0,
                surface_s: float = 300.0, t_trans: float = 60.0, rng_heading=(40.0, -70.0, 25.0)):
    """Channels of a saw-tooth mission: surface, dive, inflect, climb, surface, ... ."""
    speed, pitch, heading = Channel(0.0), Channel(0.0), Channel(20 * DEG)
    g = glide_deg * DEG
    # depth gained while pitching over from 0 to -g and speeding up from 0 to u (and, mirrored, at
    # the surface); the inflection at the bottom descends as much as it climbs (odd in time)
    x = np.linspace(0, 1, 20001)
    s, _ = smoothstep7(x)
    d_trans = float(np.trapezoid(u * s * np.sin(g * s), x) * t_trans)
    x = np.linspace(0, 0.5, 20001)
    s2, _ = smoothstep7(x)
    d_half = float(np.trapezoid(u * np.sin(g - 2 * g * s2), x) * t_trans)
    cruise = (depth_max - d_trans - d_half) / (u * np.sin(g))
    dive = 2 * (t_trans + cruise) + t_trans
    t = surface_s
    k = 0
    while t + dive + 30.0 <= duration:
        speed.step(t, t_trans, u)
        pitch.step(t, t_trans, -g)
        t += t_trans + cruise
        pitch.step(t, t_trans, 2 * g)
        t += t_trans + cruise
        speed.step(t, t_trans, -u)
        pitch.step(t, t_trans, -g)
        t += t_trans
        heading.step(t + 30.0, 60.0, rng_heading[k % len(rng_heading)] * DEG)
        k += 1
        t += surface_s
    return speed, pitch, heading, k, cruise


GLIDER_CURRENT = (0.05, 0.03)


def _glider(lat, lon, duration, rate, current=None, aoa_deg=0.0, imu: bool = True, depth_max: float = 200.0):
    """glider-sawtooth (imu: an IMU, a speed log, mag and ahrs at the IMU rate, GPS at 1 Hz at the
    surface) or glider-noimu (no IMU, no speed log, no magnetometer: ahrs and depth every 4 s, a fix
    a minute at the surface; the speed through the water is for a flight model to find). The angle of
    attack turns the path below the nose: |path| = |pitch| + aoa once |pitch| >> 5 deg (the
    trajectory's tanh taper, 1 - 6e-5 of it at the 26 deg of the cruise), so the true speed is
    |w| / sin(|pitch| + aoa) there, the flight model's relation (glider-noimu: from |pitch| = 10 deg,
    where the flight model starts to trust it)."""
    speed, pitch, heading, n_dives, cruise = glider_plan(duration, depth_max=depth_max)
    roll = Channel(0.0).sine(1.0 * DEG, 1 / 40.0).sine(0.3 * DEG, 1 / 11.0, 1.0)
    ce, cn = GLIDER_CURRENT if current is None else current
    traj = Trajectory(heading, pitch, roll, speed, lat, lon, 0.0, current_n=(ce, cn, 0.0),
                      duration=duration, aoa=aoa_deg * DEG)
    notes = [f"{n_dives} dive(s) planned to {depth_max:g} m at +-26 deg of pitch (deeper with an angle of attack), "
             "0.3 m/s through the water, "
             f"current ({ce}, {cn}) m/s east/north" + (f", angle of attack {aoa_deg} deg" if aoa_deg else "")]
    if n_dives == 0:
        notes.append("duration too short for a full dive: the glider stays at the surface")
    if imu:
        rates = {"mag": rate, "ahrs": rate, "gps": 1.0, "speed": 1.0, "depth": 1.0}
        return Scenario("glider-sawtooth", traj, rates, rate, gps_h_rms=2.0, gps_v_rms=3.0,
                        gps_when="surface", has_depth=True, notes=notes)
    traj.grid_step = 0.2   # no IMU to integrate: a coarser quadrature grid keeps days of mission in memory
    # the angle of attack reaches full strength by |pitch| = 10 deg (tanh(5) = 1 - 9e-5), where the
    # flight model starts to trust the pitch: path = pitch + sign(pitch) aoa wherever it flies
    traj.aoa_pitch = 2.0 * DEG
    rates = {"ahrs": 1 / NOIMU_ATTITUDE_S, "depth": 1 / NOIMU_ATTITUDE_S, "gps": 1 / NOIMU_GPS_S}
    notes.append(f"no IMU, no speed log: ahrs and depth every {NOIMU_ATTITUDE_S:g} s, a GPS fix every "
                 f"{NOIMU_GPS_S:g} s at the surface, one clock")
    return Scenario("glider-noimu", traj, rates, rate, ahrs_rms_deg=NOIMU_AHRS_RMS_DEG, gps_h_rms=2.0,
                    gps_v_rms=3.0, gps_when="surface", has_depth=True, has_imu=False, clock_delays={},
                    notes=notes)


def build(name: str, duration: float | None = None, imu_rate: float | None = None,
          lat_deg: float | None = None, lon_deg: float | None = None, current=None,
          aoa_deg: float | None = None, dive_depth: float | None = None) -> Scenario:
    """The scenario ``name`` with its defaults for anything not given (``dive_depth`` [m]: the
    gliders' planned dive depth, default 200)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})")
    duration = DEFAULT_DURATION[name] if duration is None else float(duration)
    rate = DEFAULT_IMU_RATE[name] if imu_rate is None else float(imu_rate)
    dlat, dlon = DEFAULT_START.get(name, DEFAULT_LATLON)
    lat = (dlat if lat_deg is None else lat_deg) * DEG
    lon = (dlon if lon_deg is None else lon_deg) * DEG
    if name == "static-bench":
        return _static(lat, lon, duration, rate)
    if name in ("mag-tumble", "mag-glider"):
        return _tumble(lat, lon, duration, rate, glider=name == "mag-glider")
    if name in ("trolley-line", "trolley-rect"):
        return _trolley(lat, lon, duration, rate, rect=name == "trolley-rect")
    aoa = DEFAULT_AOA_DEG[name] if aoa_deg is None else aoa_deg
    return _glider(lat, lon, duration, rate, current, aoa, imu=name == "glider-sawtooth",
                   depth_max=200.0 if dive_depth is None else float(dive_depth))
