"""``gins calibrate``: sensor calibration commands (allan, mag)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from gins.cli.common import dumps, parse_topics, run_command, topic_option
from gins.io import read_log
from gins.io.atomic import check_not_input

log = logging.getLogger(__name__)


@click.group()
def calibrate() -> None:
    """Calibrate sensors from bench logs; results go into a profile TOML."""


def _write_profile(out: str, update: dict, inputs: list[str], header: str) -> None:
    from gins import profile

    check_not_input(out, inputs)
    base = profile.load(out) if Path(out).is_file() else {"meta": {"name": Path(out).stem}}
    merged = profile.merge(base, update)
    profile.save(merged, out, header=header)


@calibrate.command()
@click.argument("log_path", metavar="LOG", type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(),
              help="Profile TOML to write; an existing one is merged (other sections kept).")
@click.option("--plot", type=click.Path(), help="Write the ADEV figure (PNG) here.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object (SI units).")
@click.option("--taus-per-decade", type=click.IntRange(2, 50), default=10, show_default=True)
@click.option("--skip", type=float, default=0.0, show_default=True, help="Seconds to skip at the start (warm-up).")
@click.option("--stream", default="imu", show_default=True, help="Stream holding gyro_* and accel_*.")
@click.option("--segment", type=click.Choice(["all", "longest"]), default="all", show_default=True,
              help="'longest': fit the longest gap-free segment instead of refusing a log with gaps.")
@topic_option
@run_command
def allan(log_path, output, plot, as_json, taus_per_decade, skip, stream, segment, topics) -> None:
    """Fit the MEMS noise constants (T, K1, K2, K3 per axis) from a static bench LOG.

    Overlapping Allan deviation of the six axes, the model fit of white noise (K3),
    Gauss-Markov bias instability (K1, T) and random walk (K2) with 95% intervals,
    and the IEEE Std 952 read-offs (N, B, K) for comparison with datasheets.
    """
    from gins.calib import imu_noise

    check_not_input(output, [log_path])
    lg = read_log(log_path, parse_topics(topics))
    res = imu_noise.calibrate(lg, stream=stream, skip_s=skip, taus_per_decade=taus_per_decade, segment=segment)
    for w in res["warnings"]:
        log.warning("%s", w)
    _write_profile(output, imu_noise.profile_section(res, log_path), [log_path],
                   header=f"gins calibration profile; [imu] estimated by gins calibrate allan from {log_path}")
    if plot:
        from gins.calib.plots import allan_figure

        allan_figure(res, plot)
    if as_json:
        click.echo(dumps({k: res[k] for k in ("gyro", "accel", "sample_rate_hz", "duration_s", "n_samples",
                                              "taus", "checks", "warnings")}))
    else:
        click.echo(f"{log_path}: {res['n_samples']} samples at {res['sample_rate_hz']:.3f} Hz, "
                   f"{res['duration_s'] / 3600:.2f} h")
        click.echo(imu_noise.datasheet_table(res))
        click.echo(f"profile written: {output}" + (f"; figure: {plot}" if plot else ""))
