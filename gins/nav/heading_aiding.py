"""Which heading aids an INS filter (``--heading-aiding``), and its initial heading without a magnetometer.

``mag``: the magnetometer heading (``gins.nav.measurements.heading``); ``ahrs``: the heading of the
log's AHRS orientation (``gins.nav.measurements.ahrs_heading``: a ROS ``sensor_msgs/Imu``
orientation, an autopilot's attitude); ``none``: no heading measurement (odometry and the gyro
carry it); ``auto``: the magnetometer when the log has one, else the AHRS heading when an ``ahrs``
stream has one, else none. Never both: an AHRS heading is mostly that magnetometer, and both would
count it twice.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gins.errors import InputError
from gins.nav.initial_alignment import circular_mean
from gins.nav.measurements import ahrs_heading
from gins.units import NS

CHOICES = ("auto", "mag", "ahrs", "none")
#: the measurement model each choice puts in the run (``Options.use``)
MODEL = {"mag": "heading", "ahrs": "ahrs_heading", "none": None}


def has_mag(lg) -> bool:
    """The log has magnetometer rows (a filter's ``LogView`` knows them by count, a ``Log`` holds them)."""
    counts = getattr(lg, "counts", None)
    if counts is not None:
        return counts.get("mag", 0) > 0
    return "mag" in lg.streams and len(lg["mag"]) > 0


def has_ahrs_heading(lg) -> bool:
    """The log has an ``ahrs`` stream with a finite heading (the filter's view holds its thinned rows)."""
    if "ahrs" not in lg.streams or "heading" not in lg["ahrs"].columns:
        return False
    return bool(np.isfinite(lg["ahrs"]["heading"].to_numpy(dtype=float)).any())


def choose(lg, choice: str) -> tuple[str, str]:
    """(``mag`` | ``ahrs`` | ``none``, why) for ``choice`` on the log ``lg``.

    Raises InputError when the chosen sensor is not in the log."""
    if choice not in CHOICES:
        raise InputError(f"--heading-aiding must be one of {', '.join(CHOICES)}")
    mag, ahrs = has_mag(lg), has_ahrs_heading(lg)
    src = lg.source or "the log"
    if choice == "mag" and not mag:
        raise InputError(f"{src}: --heading-aiding mag: the log has no magnetometer (mag stream)"
                         + ("; its ahrs stream has a heading: --heading-aiding ahrs" if ahrs else ""))
    if choice == "ahrs" and not ahrs:
        raise InputError(f"{src}: --heading-aiding ahrs: the log has no ahrs stream with a heading")
    if choice != "auto":
        return choice, "--heading-aiding " + choice
    if mag:
        return "mag", "auto: the log has a magnetometer"
    if ahrs:
        return "ahrs", "auto: no magnetometer; the ahrs stream's heading"
    return "none", "auto: neither a magnetometer nor an ahrs heading"


def with_heading_aiding(opts, lg, prof: dict):
    """(``opts`` with ``use`` holding the chosen heading model in place of either, the record for
    the solution's metadata: requested, used, why, and for ``ahrs`` the stream's heading reference
    and the measurement's std [deg] with its origin). A ``use`` with neither heading model (a
    library caller's choice) is kept as it is."""
    others = tuple(u for u in opts.use if u not in ("heading", "ahrs_heading"))
    if len(others) == len(opts.use):
        return opts, {"requested": opts.heading_aiding, "used": "none", "why": "no heading model in Options.use"}
    used, why = choose(lg, opts.heading_aiding)
    record = {"requested": opts.heading_aiding, "used": used, "why": why}
    if used == "ahrs":
        std, origin = ahrs_heading.std_deg(opts, prof.get("aiding", {}))
        record.update(heading_reference=lg.stream_meta.get("ahrs", {}).get("heading_reference", "true"),
                      std_deg=std, std_from=origin)
    return replace(opts, use=others + ((MODEL[used],) if MODEL[used] else ())), record


def initial_heading(lg, declination: float, t_first: int, align_s: float) -> float | None:
    """The initial true heading [rad] from the ``ahrs`` stream: the circular mean of its headings
    over the first ``align_s`` seconds from ``t_first`` [ns] (else its first heading), made true
    with ``declination`` [rad] when magnetic; None without one."""
    t, psi = ahrs_heading.true_heading(lg, declination)
    if not len(t):
        return None
    sel = t <= t_first + align_s * NS
    return float(circular_mean(psi[sel] if sel.any() else psi[:1]))


def describe(record: dict, decl_deg: float) -> str:
    """One line for the terminal: what heading aids the run and why (``decl_deg`` the run's
    declination [deg])."""
    s = f"heading aiding: {record['used']} ({record['why']}"
    if record["used"] == "ahrs":
        s += f"; std {record['std_deg']:g} deg, {record['std_from']}"
        if record["heading_reference"] == "magnetic":
            s += f"; magnetic, declination {decl_deg:+.2f} deg added"
    return s + ")"
