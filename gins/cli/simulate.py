"""``gins simulate``: realistic logs with ground truth (docs/simulation.md)."""

from __future__ import annotations

import logging
import time

import click

from gins.cli.common import emit, finite, json_option, log_summary, parse_seconds, run_command
from gins.errors import InputError
from gins.io import write_log
from gins.profile import load
from gins.sim import SCENARIOS
from gins.sim import simulate as run_simulation

log = logging.getLogger(__name__)

MAX_DURATION_S = 30 * 86400.0
MAX_RATE_HZ = 10_000.0
MAX_IMU_SAMPLES = 10_000_000  # about 28 h at 100 Hz: memory stays within a few GB


def _delays(pairs) -> dict[str, float] | None:
    if not pairs:
        return None
    from gins.sim.simulate import DEFAULT_CLOCK_DELAYS

    given = parse_seconds(pairs, "--clock-delay")
    for k, v in given.items():
        if not abs(v) < 3600:  # also NaN
            raise click.BadParameter(f"{k}={v}: a delay must be finite and under an hour", param_hint="--clock-delay")
    return {**DEFAULT_CLOCK_DELAYS, **given}


@click.command()
@click.argument("scenario", type=click.Choice(SCENARIOS))
@click.option("-o", "--output", required=True, type=click.Path(), help="Output .mcap file (or Parquet folder).")
@click.option("--duration", type=float, callback=finite(0, MAX_DURATION_S, low_open=True),
              help="Seconds (default per scenario: bench 7200, tumble 600, "
              "mag-glider 1800, trolley-line 300, trolley-rect 330, glider 3600, glider-noimu 11000: "
              "3 dives).")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (same seed, same bytes).")
@click.option("--imu-rate", type=float, callback=finite(0, MAX_RATE_HZ, low_open=True),
              help="IMU rate [Hz] (default: 1 for the trolleys, as in the "
              "paper; 100 for bench and tumble; 10 for the glider).")
@click.option("--profile", "profile_path", type=click.Path(), help="Sensor constants (TOML profile); "
              "default: the built-in truth, as in calibration/sim-truth.toml.")
@click.option("--start-lat", type=float, callback=finite(-89.0, 89.0), help="Start latitude [deg].")
@click.option("--start-lon", type=float, callback=finite(-360.0, 360.0), help="Start longitude [deg].")
@click.option("--date", default="2026-06-01", show_default=True, help="Date (YYYY-MM-DD): geomagnetic "
              "field and log epoch (12:00 UTC).")
@click.option("--clock-delay", "delays", multiple=True, metavar="STREAM=SECONDS",
              help="Seconds added to a stream's stamps (default ahrs=0.35, mag=-0.12, gps=0.2); "
                   "`gins align` should find offset = -delay.")
@click.option("--dropout", type=float, default=0.0, show_default=True, callback=finite(0.0, 0.99),
              help="Probability that an aiding sample (mag, ahrs, gps, speed, depth) is lost.")
@click.option("--truth-rate", type=float, callback=finite(0, MAX_RATE_HZ, low_open=True),
              help="Rate of the truth stream [Hz]; must divide the IMU rate "
              "(default: the IMU rate).")
@click.option("--no-clean", is_flag=True, help="Do not write the error-free imu_clean and mag_clean streams.")
@click.option("--aiding-rate", type=float, callback=finite(0, MAX_RATE_HZ, low_open=True),
              help="Rate [Hz] of mag and ahrs (default per scenario).")
@click.option("--zstd-level", type=click.IntRange(1, 22), default=1, show_default=True,
              help="MCAP chunk compression level (19: smallest files, slow).")
@click.option("--current", "current", metavar="E,N", help="Gliders: ocean current east,north [m/s] "
              "(default 0.05,0.03).")
@click.option("--aoa", "aoa_deg", type=float,
              help="Gliders: angle of attack [deg]; the glide path is steeper than the pitch by it "
              "(default 0 for glider-sawtooth, 3 for glider-noimu).")
@click.option("--speed-scale", type=float, default=1.0, show_default=True,
              help="glider-sawtooth: the speed log reads this times the true speed through the water.")
@click.option("--dive-depth", type=float, metavar="M",
              help="Gliders: planned dive depth [m] (default 200; 20 m: a dive of ~7 min).")
@json_option
@run_command
def simulate(scenario, output, duration, seed, imu_rate, profile_path, start_lat, start_lon, date,
             delays, dropout, truth_rate, no_clean, aiding_rate, zstd_level, current, aoa_deg, speed_scale,
             dive_depth, as_json) -> None:
    """Simulate SCENARIO into a log with ground truth.

    \b
    static-bench     motionless IMU (for gins calibrate allan)
    mag-tumble       IMU and magnetometer turned through the sphere (hard/soft iron)
    mag-glider       the coverage a glider gives: full heading, pitch +-30, roll +-20 deg
    trolley-line     the paper's straight-line land test, ~0.5 m/s, 1 s sample time
    trolley-rect     the paper's rectangle test
    glider-sawtooth  dives to 200 m at +-26 deg, current, GPS at the surface only
    glider-noimu     the same dives without an IMU or a speed log: ahrs and depth every 4 s,
                     a fix a minute at the surface, 3 deg angle of attack (for --filter dr)

    \b
    Examples:
      gins simulate trolley-rect -o rect.mcap --seed 4
      gins simulate glider-sawtooth -o dive.mcap --current 0.10,0.05 --aoa 2.5
      gins simulate glider-noimu -o noimu.mcap --duration 11000
    """
    from gins.sim.scenarios import DEFAULT_DURATION, DEFAULT_IMU_RATE

    base_rate = (truth_rate or DEFAULT_IMU_RATE[scenario]) if scenario == "glider-noimu" else \
        (imu_rate or DEFAULT_IMU_RATE[scenario])   # glider-noimu: no IMU, the truth's epochs
    n = (duration or DEFAULT_DURATION[scenario]) * base_rate
    if n > MAX_IMU_SAMPLES:
        raise InputError(f"{output}: {n:.3g} IMU samples asked (duration x IMU rate), more than gins simulates "
                         f"in one run ({MAX_IMU_SAMPLES:.0e}); shorten --duration or lower --imu-rate")
    if output.endswith((".parquet",)):
        raise InputError(f"{output}: the output is a .mcap file or a folder name, not a .parquet file")
    prof = load(profile_path) if profile_path else None
    t0 = time.perf_counter()
    lg = run_simulation(scenario, duration=duration, seed=seed, imu_rate=imu_rate, profile=prof,
                        start_lat=start_lat, start_lon=start_lon, date=date,
                        clock_delays=_delays(delays), dropout=dropout, truth_rate=truth_rate,
                        clean=not no_clean, aiding_rate=aiding_rate, current=_current(current),
                        aoa_deg=aoa_deg, speed_scale=speed_scale, dive_depth=dive_depth)
    if profile_path:
        lg.meta["sim.profile_path"] = str(profile_path)
    write_log(lg, output, inputs=[profile_path] if profile_path else [], level=zstd_level)
    n = sum(len(df) for df in lg.streams.values())
    log.info("simulated in %.2f s", time.perf_counter() - t0)
    emit(log_summary(output, lg, scenario=scenario, duration_s=float(lg.meta["sim.duration_s"]), seed=seed),
         f"{output}: {scenario}, {float(lg.meta['sim.duration_s']):.0f} s, "
         f"{len(lg.streams)} streams ({', '.join(lg.streams)}), {n} samples", as_json)


def _current(text: str | None):
    if text is None:
        return None
    try:
        e, n = (float(v) for v in text.split(","))
    except ValueError:
        raise click.BadParameter(f"{text!r}: expected E,N in m/s", param_hint="--current") from None
    return e, n
