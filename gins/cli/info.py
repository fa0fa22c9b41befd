"""``gins info``: what is in a log, in the manner of ``mcap info`` / ``ros2 bag info``."""

from __future__ import annotations

import datetime as dt

import click

from gins.cli.common import dumps, finite, parse_topics, run_command, topic_option
from gins.io import read_columns
from gins.io.streams import STREAMS, Log
from gins.timing import stream_timing
from gins.units import NS


def log_info(lg: Log, gap_factor: float = 3.0, columns: dict | None = None) -> dict:
    """The summary ``gins info --json`` prints, as a dict.

    ``columns`` ({stream: {column: array}}, ``gins.io.read_columns``) stands for the streams of a
    Log read without rows; None: the Log's own DataFrames.
    """
    if columns is None:
        columns = {name: {c: df[c].to_numpy() for c in df.columns} for name, df in lg.streams.items()}
    streams = {}
    for name, cols in columns.items():
        meta = lg.stream_meta.get(name, {})
        spec = STREAMS.get(name)
        timing = stream_timing(cols["t"], gap_factor)
        streams[name] = {"topic": meta.get("topic", spec.topic if spec else f"/{name}"),
                         "type": meta.get("type", spec.msg_type if spec else ""),
                         "columns": [c for c in cols if c != "t"], **timing}
    return {"source": lg.source, "streams": streams, "skipped": lg.skipped, "problems": lg.problems}


def _iso(ns: int | None) -> str:
    if ns is None:
        return "-"
    return dt.datetime.fromtimestamp(ns / NS, dt.UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


def format_info(d: dict) -> str:
    lines = [f"log:      {d['source']}"]
    starts = [s["start_ns"] for s in d["streams"].values() if s["start_ns"] is not None]
    ends = [s["end_ns"] for s in d["streams"].values() if s["end_ns"] is not None]
    if starts:
        lines.append(f"start:    {_iso(min(starts))} UTC")
        lines.append(f"end:      {_iso(max(ends))} UTC")
        lines.append(f"duration: {(max(ends) - min(starts)) / NS:.3f} s")
    lines.append(f"streams:  {len(d['streams'])}")
    hdr = (f"  {'stream':<10} {'topic':<14} {'type':<32} {'count':>9} {'rate Hz':>9} {'jitter':>9} "
           f"{'gaps':>5} {'dup':>5} {'disorder':>8}")
    lines.append(hdr)
    for name, s in d["streams"].items():
        rate = f"{s['rate_hz']:.3f}" if s["rate_hz"] else "-"
        jit = f"{s['jitter_s'] * 1e3:.3f}ms" if s["jitter_s"] is not None else "-"
        lines.append(f"  {name:<10} {s['topic']:<14} {s['type']:<32} {s['count']:>9} {rate:>9} "
                     f"{jit:>9} {len(s['gaps']):>5} {s['duplicates']:>5} {s['non_monotonic']:>8}")
    for name, s in d["streams"].items():
        for g in s["gaps"][:5]:
            lines.append(f"  gap in {name}: {g['duration_s']:.3f} s from {_iso(g['start_ns'])}")
        if len(s["gaps"]) > 5:
            lines.append(f"  ... and {len(s['gaps']) - 5} more gaps in {name}")
    for topic, s in d["skipped"].items():
        lines.append(f"  skipped topic {topic} ({s['type'] or 'no schema'}, {s['count']} messages): "
                     f"{s['reason']}")
    for p in d["problems"]:
        lines.append(f"  warning: {p}")
    return "\n".join(lines)


@click.command()
@click.argument("log_path", metavar="LOG", type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
@click.option("--gap-factor", default=3.0, show_default=True, callback=finite(1.0, 1e9, low_open=True),
              help="An interval longer than this times the median one is a gap.")
@topic_option
@run_command
def info(log_path: str, as_json: bool, gap_factor: float, topics) -> None:
    """Streams of a log (MCAP file or Parquet folder): type, count, span, rate, jitter, gaps.

    Duplicate and out-of-order stamps are counted, topics of unknown types listed,
    and what a damaged file lost (messages, bytes, time span) said.

    \b
    Examples:
      gins info sample_logs/trolley-rect.mcap
      gins info aligned/ --json
    """
    lg, columns = read_columns(log_path, parse_topics(topics), warn=not as_json)
    d = log_info(lg, gap_factor, columns)
    click.echo(dumps(d) if as_json else format_info(d))
