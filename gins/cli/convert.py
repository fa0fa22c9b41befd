"""``gins convert``: MCAP <-> Parquet folder, lossless for the streams of docs/data-model.md#the-streams."""

from __future__ import annotations

import logging

import click

from gins.cli.common import counts_summary, emit, json_option, parse_topics, run_command, topic_option

log = logging.getLogger(__name__)


@click.command()
@click.argument("src", metavar="IN", type=click.Path())
@click.argument("dst", metavar="OUT", type=click.Path())
@click.option("--to", "fmt", type=click.Choice(["mcap", "parquet"]),
              help="Output format (default: mcap when OUT ends in .mcap, else a Parquet folder).")
@click.option("--stream", "streams", multiple=True, help="Only these streams (repeatable).")
@click.option("--zstd-level", type=click.IntRange(1, 22), default=1, show_default=True,
              help="MCAP output: chunk compression level (19: smallest files, slow).")
@json_option
@topic_option
@run_command
def convert(src: str, dst: str, fmt: str | None, streams, zstd_level: int, as_json: bool, topics) -> None:
    """Convert a log between MCAP and a Parquet folder (one <stream>.parquet per stream).

    The output is written atomically and never over the input. What a damaged
    input lost is said on stderr; the output holds what could be read. The log is
    read and written a piece at a time (Parquet batches, MCAP chunks): memory does
    not grow with its length.

    \b
    Examples:
      gins convert sample_logs/glider-sawtooth.mcap glider/
      gins convert glider/ glider.mcap --zstd-level 19
    """
    from gins.io.convert import convert_log, returning_memory_pool

    returning_memory_pool()
    _, counts = convert_log(src, dst, fmt, parse_topics(topics), streams, level=zstd_level)
    n = sum(counts.values())
    log.info("wrote %s: %d streams, %d samples", dst, len(counts), n)
    emit(counts_summary(dst, counts, input=str(src)), f"{dst}: {len(counts)} streams, {n} samples", as_json)
