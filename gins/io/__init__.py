"""The I/O layer: every file gins reads or writes goes through here.

>>> from gins.io import read_log, write_log
>>> log = read_log("sample_logs/trolley-rect.mcap")     # MCAP or Parquet folder
>>> log["imu"].head()                                    # pandas, SI units, t in ns
>>> write_log(log, "out/trolley")                        # a Parquet folder
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from gins.errors import InputError
from gins.io.atomic import atomic_dir, atomic_file, check_not_input
from gins.io.streams import STREAMS, Log, StreamSpec

# gins.io.parquet (pyarrow; pandas only where a DataFrame is made) and the MCAP modules (mcap) are
# imported where such a file is read or written: a run on a Parquet folder imports no MCAP code

__all__ = ["STREAMS", "Log", "StreamSpec", "detect_format", "mcap_output", "parquet_output", "read_columns",
           "read_log", "write_log"]

log = logging.getLogger(__name__)


def detect_format(path: str | os.PathLike) -> str:
    """``mcap`` or ``parquet`` for an existing input path; a clear error otherwise."""
    p = Path(path)
    try:
        if not p.exists():
            raise InputError(f"{path}: no such file or folder")
        if p.is_dir():
            return "parquet"
        with open(p, "rb") as fh:
            head = fh.read(8)
    except (OSError, ValueError) as exc:  # a name too long, a NUL byte, a device that cannot be read
        raise InputError(f"{path!r}: cannot be read ({getattr(exc, 'strerror', None) or exc})") from None
    from gins.io.mcap_format import MAGIC

    if head == MAGIC:
        return "mcap"
    if head[:4] == b"PAR1":
        return "parquet"
    raise InputError(f"{path}: not an MCAP file or a Parquet folder")


IGNORE_CRC = False  # the default of read_log's ignore_crc (the CLI's --ignore-crc sets it per command)


def read_log(path: str | os.PathLike, topics: dict[str, str] | None = None, warn: bool = True,
             ignore_crc: bool | None = None, streams=None) -> Log:
    """Read a log from an MCAP file or a Parquet folder.

    Parameters
    ----------
    path : MCAP file, Parquet folder of ``<stream>.parquet``, or one such file
    topics : {stream: topic} overrides for MCAP input
    warn : log the problems found (truncation, lost messages, skipped topics) as warnings
    ignore_crc : MCAP: read chunks whose CRC fails instead of dropping them (None: ``IGNORE_CRC``)
    streams : names of the streams to read (None: all); the others are not decoded
    """
    if ignore_crc is None:
        ignore_crc = IGNORE_CRC
    fmt = detect_format(path)
    if fmt == "mcap":
        from gins.io.mcap_log import read_mcap

        lg = read_mcap(path, topics, ignore_crc=ignore_crc, streams=streams)
    else:
        from gins.io.parquet import read_parquet_dir

        lg = read_parquet_dir(path, streams)
    if warn:
        warn_problems(lg, path)
    return lg


def read_columns(path: str | os.PathLike, topics: dict[str, str] | None = None, warn: bool = True,
                 ignore_crc: bool | None = None, streams=None) -> tuple[Log, dict[str, dict[str, np.ndarray]]]:
    """``read_log`` as numpy columns: (the Log, {stream: {column: array}}); an MCAP file is read
    without pandas (``read_mcap_columns``: the Log then holds no rows, only the read's metadata,
    stream metadata, skipped topics and problems), a Parquet folder as ``read_log`` reads it."""
    if ignore_crc is None:
        ignore_crc = IGNORE_CRC
    if detect_format(path) != "mcap":
        lg = read_log(path, topics, warn=warn, streams=streams)
        return lg, {name: {c: df[c].to_numpy() for c in df.columns} for name, df in lg.streams.items()}
    from gins.io.mcap_log import read_mcap_columns

    lg, columns = read_mcap_columns(path, topics, ignore_crc=ignore_crc, streams=streams)
    if warn:
        warn_problems(lg, path)
    return lg, columns


def warn_problems(lg: Log, path: str | os.PathLike) -> None:
    """Log a read's problems as warnings and its skipped topics as information."""
    for p in lg.problems:
        log.warning(p)
    for topic, s in lg.skipped.items():
        log.info("%s: topic %s skipped: %s", path, topic, s["reason"])


def _check_output(path: str | os.PathLike, inputs) -> Path:
    if "\x00" in os.fspath(path):
        raise InputError(f"{path!r}: a path cannot hold a NUL byte")
    out = Path(path)
    if not out.name or out.name in (".", "..") or Path.cwd().resolve().is_relative_to(out.resolve()):
        raise InputError(f"{path!r}: not a name for an output file or folder")
    check_not_input(path, inputs)
    return out


def _check_folder(out: Path) -> None:
    if out.is_dir():
        other = sorted(p.name for p in out.iterdir() if not (p.is_file() and p.suffix == ".parquet"))
        if other:
            raise InputError(f"{out}: the folder exists and holds more than <stream>.parquet files "
                             f"({', '.join(other[:3])}{', ...' if len(other) > 3 else ''}); "
                             "choose another output")


@contextlib.contextmanager
def parquet_output(path: str | os.PathLike, inputs=()) -> Iterator[Path]:
    """A Parquet output folder written a file (or a row group) at a time: the temporary folder to
    write ``<stream>.parquet`` files into, which takes the place of ``path`` once complete (see
    ``atomic_dir``); the checks and errors of ``write_log``. ``inputs``: paths it must not overwrite."""
    out = _check_output(path, inputs)
    with _write_errors(path):
        _check_folder(out)
        with atomic_dir(path) as tmp:
            yield tmp


@contextlib.contextmanager
def mcap_output(path: str | os.PathLike, inputs=()) -> Iterator[BinaryIO]:
    """An MCAP output file written as it comes: the temporary file to write, which takes the place
    of ``path`` once complete (see ``atomic_file``); the checks and errors of ``write_log``.
    ``inputs``: paths it must not overwrite."""
    _check_output(path, inputs)
    with _write_errors(path):
        with atomic_file(path) as fh:
            yield fh


@contextlib.contextmanager
def _write_errors(path: str | os.PathLike) -> Iterator[None]:
    """An output's OSError as one line naming it ("cannot write"); a missing or forbidden path is
    left to the CLI, which names the file."""
    try:
        yield
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError):
        raise
    except OSError as exc:  # no space left, a name too long, a read-only file system, ...
        raise InputError(f"{path}: cannot write ({exc.strerror or exc})") from None


def write_log(lg: Log, path: str | os.PathLike, fmt: str | None = None,
              topics: dict[str, str] | None = None, inputs=(), level: int = 1) -> None:
    """Write a log atomically as MCAP (``*.mcap``) or a Parquet folder (anything else).

    ``inputs`` are paths the output must not overwrite; ``level`` (zstd) applies to MCAP.
    """
    sources = [s for s in (lg.source or "").split(",") if s]
    inputs = [*inputs, *sources]
    _check_output(path, inputs)
    fmt = fmt or ("mcap" if str(path).endswith(".mcap") else "parquet")
    if fmt == "mcap":
        from gins.io.mcap_log import write_mcap

        with mcap_output(path, inputs) as fh:
            write_mcap(lg, fh, topics, level=level)
    elif fmt == "parquet":
        from gins.io.parquet import write_parquet_dir

        with parquet_output(path, inputs) as tmp:
            write_parquet_dir(lg, tmp)
    else:
        raise ValueError(f"unknown format {fmt!r}")
