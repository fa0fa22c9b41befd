"""What every command shares: error reporting, logging, JSON output, topic options."""

from __future__ import annotations

import errno
import functools
import json
import logging
import sys
import traceback

import click
import numpy as np

from gins.errors import GinsError

log = logging.getLogger("gins")


def run_command(fn):
    """Turn user errors into one line on stderr and exit status 2 (no traceback)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            try:
                return fn(*args, **kwargs)
            except BaseException:
                terminal = sys.modules.get("gins.cli.terminal")
                if terminal is not None:
                    terminal.stop_live()   # a bar left mid-step: the message goes below it
                raise
        except click.exceptions.ClickException:
            raise  # usage errors: click prints them (exit 2)
        except GinsError as exc:
            click.echo(f"gins: error: {exc}", err=True)
            sys.exit(2)
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
            click.echo(f"gins: error: {exc.filename or ''}: {exc.strerror}", err=True)
            sys.exit(2)
        except MemoryError:
            click.echo("gins: error: out of memory", err=True)
            sys.exit(3)
        except KeyboardInterrupt:
            click.echo("gins: interrupted", err=True)
            sys.exit(130)
        except Exception as exc:  # a bug: say so in one line, traceback with -v
            # a path given that the system refuses (a name too long, a loop of links): the user's error;
            # pathlib's resolve (up to Python 3.12) raises a loop as a RuntimeError from the OSError
            os_exc = exc.__context__ if isinstance(exc, RuntimeError) else exc
            if isinstance(os_exc, OSError) and os_exc.errno in (errno.ENAMETOOLONG, errno.ELOOP):
                click.echo(f"gins: error: {os_exc.filename or ''}: {os_exc.strerror}", err=True)
                sys.exit(2)
            if log.isEnabledFor(logging.DEBUG):
                traceback.print_exc()
            click.echo(f"gins: internal error: {type(exc).__name__}: {exc} "
                       "(run with -v for the traceback, and please report it)", err=True)
            sys.exit(70)

    return wrapper


def _default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def json_option(fn):
    """``--json``: the command's summary as one JSON object on stdout instead of its text."""
    return click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")(fn)


def log_summary(output, lg, **extra) -> dict:
    """What a command that writes a log reports: the output, its streams with their row counts."""
    return counts_summary(output, {name: len(df) for name, df in lg.streams.items()}, **extra)


def counts_summary(output, counts: dict[str, int], **extra) -> dict:
    """``log_summary`` of a log written a piece at a time: ``counts`` {stream: rows written}."""
    return {"output": str(output), "streams": dict(counts), "samples": sum(counts.values()), **extra}


def emit(summary: dict, text: str, as_json: bool) -> None:
    """The summary as JSON (``--json``) or the text for a person."""
    click.echo(dumps(summary) if as_json else text)


def dumps(obj) -> str:
    """JSON text of an object that may hold numpy scalars and arrays (NaN -> null)."""
    return json.dumps(_nan_to_none(obj), default=_default, indent=2, allow_nan=False)


def _nan_to_none(o):
    if isinstance(o, dict):
        return {k: _nan_to_none(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_nan_to_none(v) for v in o]
    if isinstance(o, float | np.floating) and not np.isfinite(o):
        return None
    if isinstance(o, np.ndarray):
        return _nan_to_none(o.tolist())
    return o


def parse_topics(pairs: tuple[str, ...]) -> dict[str, str]:
    """``("imu=/imu/data", ...)`` -> ``{"imu": "/imu/data"}``."""
    out = {}
    for p in pairs:
        stream, sep, topic = p.partition("=")
        if not sep or not stream or not topic:
            raise click.BadParameter(f"{p!r}: expected STREAM=TOPIC", param_hint="--topic")
        out[stream] = topic
    return out


def parse_seconds(pairs: tuple[str, ...], option: str) -> dict[str, float]:
    """``("ahrs=-0.35", ...)`` -> ``{"ahrs": -0.35}``; a usage error naming ``option`` otherwise."""
    out = {}
    for p in pairs:
        k, sep, v = p.partition("=")
        try:
            out[k] = float(v)
        except ValueError:
            raise click.BadParameter(f"{p!r}: expected STREAM=SECONDS", param_hint=option) from None
        if not sep or not k:
            raise click.BadParameter(f"{p!r}: expected STREAM=SECONDS", param_hint=option)
    return out


def _set_ignore_crc(ctx, param, value):
    import gins.io

    before = gins.io.IGNORE_CRC
    gins.io.IGNORE_CRC = bool(value)  # the flag of this command only: restored when it ends, so that
    ctx.call_on_close(lambda: setattr(gins.io, "IGNORE_CRC", before))  # no later read in the process inherits it
    return value


_topic = click.option(
    "--topic", "topics", multiple=True, metavar="STREAM=TOPIC",
    help="MCAP topic of a stream, overriding the default (repeatable), e.g. imu=/imu/data.")
_crc = click.option("--ignore-crc", is_flag=True, expose_value=False, callback=_set_ignore_crc, is_eager=True,
                    help="Read MCAP chunks whose CRC fails instead of dropping them.")


def topic_option(fn):
    """``--topic`` and ``--ignore-crc``: every command that reads logs takes them."""
    return _crc(_topic(fn))


def finite(low: float | None = None, high: float | None = None, low_open: bool = False):
    """A click callback refusing NaN, infinities and values outside [low, high] (``low_open``: > low)."""

    def check(ctx, param, value):
        if value is None:
            return value
        import math

        bad = not math.isfinite(value) or (low is not None and (value <= low if low_open else value < low)) \
            or (high is not None and value > high)
        if bad:
            rng = f"{'>' if low_open else '>='} {low}" if low is not None else ""
            if high is not None:
                rng = f"{rng} and <= {high}" if rng else f"<= {high}"
            raise click.BadParameter(f"{value!r}: must be a finite number{' ' + rng if rng else ''}")
        return value

    return check
