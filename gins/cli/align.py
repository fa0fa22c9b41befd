"""``gins align``: every stream on the reference stream's clock."""

from __future__ import annotations

import click

from gins.cli.common import dumps, finite, parse_seconds, parse_topics, run_command, topic_option
from gins.io import Log, read_log, write_log


def merge_logs(logs: list[Log]) -> Log:
    """Several logs of one mission as one: streams concatenated, later files' duplicates kept for align."""
    if len(logs) == 1:
        return logs[0]
    import pandas as pd

    out = Log(source=",".join(lg.source or "" for lg in logs))
    for lg in logs:
        for name, df in lg.streams.items():
            if name in out.streams:
                out.streams[name] = pd.concat([out.streams[name], df], ignore_index=True)
            else:
                out.add(name, df, **lg.stream_meta.get(name, {}))
        out.meta.update(lg.meta)
    return out


@click.command()
@click.argument("logs", metavar="LOG...", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Aligned log: .mcap or a Parquet folder.")
@click.option("--reference", default="imu", show_default=True, help="Stream whose clock and epochs the rest follow.")
@click.option("--offset", "offsets", multiple=True, metavar="STREAM=SECONDS",
              help="Seconds added to a stream's stamps (a stream stamped 0.35 s late: -0.35). Repeatable.")
@click.option("--estimate-offsets", is_flag=True,
              help="Estimate the offsets of ahrs, mag, gps and depth from the motion both see (given --offset "
                   "wins).")
@click.option("--drift", is_flag=True, help="Also estimate a linear clock drift (ppm); applied where significant, "
              "with the offset at the reference's first stamp.")
@click.option("--max-lag", type=float, default=5.0, show_default=True, callback=finite(0.0, low_open=True),
              help="Offsets searched [s]; widened up to 4x while the best lag is at the edge, then refused.")
@click.option("--max-gap", type=float, default=2.0, show_default=True, callback=finite(0.0, low_open=True),
              help="Never interpolate across a gap longer than this [s].")
@click.option("--interpolate", multiple=True, metavar="STREAM",
              help="Resample STREAM onto the reference epochs ('all': every non-event stream). By default "
                   "streams keep their own (corrected) times with an 'epoch' column.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@topic_option
@run_command
def align(logs, output, reference, offsets, estimate_offsets, drift, max_lag, max_gap, interpolate, as_json,
          topics) -> None:
    """Put every stream of LOG... on the reference stream's clock.

    Sorts each stream (stable), drops duplicate stamps, reports disorder, gaps,
    rate and jitter; applies given clock offsets or estimates them (a
    cross-correlation peak refined by least squares: the AHRS orientation and
    the magnetometer field direction against the gyro integration, the GPS
    fixes against speed x heading, the depth against speed x pitch integrated), each
    with an uncertainty; writes the aligned log with the offsets and gap tables
    in its metadata.

    \b
    Examples:
      gins align sample_logs/trolley-rect.mcap -o aligned/ --estimate-offsets
      gins align dive.mcap -o aligned/ --offset mag=-0.12
    """
    from gins.align import align as run_align
    from gins.cli.terminal import Progress

    tmap = parse_topics(topics)
    given = parse_seconds(offsets, "--offset")
    with Progress() as pr:
        pr.step(f"gins align: reading {logs[0]}" + (f" and {len(logs) - 1} more" if len(logs) > 1 else ""))
        lg = merge_logs([read_log(p, tmap) for p in logs])
        pr.step("gins align: aligning" + (" (estimating the offsets)" if estimate_offsets else ""), 100)
        res = run_align(lg, reference, given, estimate_offsets, drift, max_gap, tuple(interpolate),
                        max_lag_s=max_lag, progress=pr.fraction)
        pr.step(f"gins align: writing {output}")
        write_log(res.log, output, inputs=list(logs))
        pr.done()
    s = res.summary
    if as_json:
        click.echo(dumps(s))
        return
    click.echo(f"reference: {reference}; output: {output}")
    for name in sorted(res.log.streams):
        o = s["offsets_s"].get(name)
        sd = s["offset_std_s"].get(name)
        txt = f"offset {o:+.4f} s" + (f" +- {sd:.4f}" if sd else " (given)") if o is not None else "offset 0"
        if name == reference:
            txt = "reference"
        d = s["drift_ppm"].get(name)
        gaps = len(s["gaps"].get(name, []))
        rate = s["rate_hz"].get(name)
        drift_txt = f"drift {d:+.1f} ppm " if d is not None else ""
        rate_txt = (f"rate {rate:.3f} Hz, {gaps} gaps, {s['dropped_duplicates'].get(name, 0)} duplicates dropped, "
                    f"{s['non_monotonic'].get(name, 0)} out of order") if rate else ""
        click.echo(f"  {name:<10} {txt:<28} {drift_txt}{rate_txt}")
    for name, c in s.get("instrument_clocks", {}).items():
        click.echo(f"  {name}: instrument clock offset {c['offset_s']:+.4f} s, drift {c['drift_ppm']:+.2f} ppm, "
                   f"residual {c['residual_std_s']:.3f} s ({c['n']} samples)")
    for name, n in s["missing_epochs"].items():
        click.echo(f"  {name}: {n} reference epochs not covered (gaps or ends)")
