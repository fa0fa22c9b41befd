"""``gins import``: vendors' glider logs into gins streams (MCAP or Parquet)."""

from __future__ import annotations

import click

from gins.cli.common import run_command
from gins.io import write_log


@click.group("import")
def import_group() -> None:
    """Import vendors' logs (Seaglider netCDF, ...) as gins logs."""


@import_group.command()
@click.argument("files", metavar="FILE.nc...", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Output .mcap file or Parquet folder.")
@run_command
def seaglider(files, output) -> None:
    """Seaglider basestation netCDF dives into streams: mag (raw counts, FLU), ahrs (eng_head made true,
    eng_pitchAng, eng_rollAng), depth, gps (the dive's fixes), speed (flight model) and dr (the
    basestation's dead reckoning). Several dives are concatenated in time order."""
    from gins.io.importers.seaglider import read_dives

    lg = read_dives(files)
    write_log(lg, output, inputs=list(files))
    n = sum(len(df) for df in lg.streams.values())
    click.echo(f"{output}: {len(files)} dive(s), streams {', '.join(sorted(lg.streams))}, {n} samples")


@import_group.command()
@click.argument("files", metavar="FILE...", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Output .mcap file or Parquet folder.")
@click.option("--cache", type=click.Path(),
              help="Folder of the .cac sensor-list cache (default: cac/ beside the files).")
@run_command
def slocum(files, output, cache) -> None:
    """Teledyne Slocum .dbd/.ebd files (through dbdreader) into streams: ahrs (m_heading, m_pitch,
    m_roll), depth, gps (surface fixes), dr (the glider's own dead reckoning) and ctd (the science
    record time with the CTD's own clock as t_instrument, a second clock for gins align)."""
    from gins.io.importers.slocum import read_files

    lg = read_files(files, cache)
    write_log(lg, output, inputs=list(files))
    n = sum(len(df) for df in lg.streams.values())
    click.echo(f"{output}: {len(files)} file(s), streams {', '.join(sorted(lg.streams))}, {n} samples")
