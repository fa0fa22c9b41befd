"""Converting a log between MCAP and a Parquet folder in bounded memory (``gins convert``).

The output is what ``write_log(read_log(src))`` writes (the same streams, columns, values,
metadata; an MCAP file byte for byte), but neither the input nor the output is ever whole in
memory: the input is read a Parquet batch or an MCAP chunk at a time, each piece is written as
it comes (a Parquet row group, MCAP chunks), so memory does not grow with the log.

- A Parquet folder is read a batch of ``rows`` rows of one stream at a time
  (``StreamReader``; pyarrow decodes a row group at a time, so a stream file's row groups bound
  what its reading takes: gins writes at most 2^20 rows a row group, 2^16 when written as it
  comes). The row-group statistics must show that each batch reads as the whole
  file would (no missing values in ``t``, ``t_log``, integer or boolean columns); otherwise, and
  for a damaged MCAP file whose channels are declared only by its summary (messages handed on
  late), the log is converted whole, as before (said at information level).
- An MCAP file is read twice, a chunk at a time: a first pass decodes the stamps (what is read,
  what is lost, whether a stream's log times differ from its stamps, i.e. has a ``t_log``
  column, each chunk's earliest log time per stream; ``stream_mcap_columns(light=True)``), the
  second decodes everything and writes it.
- An MCAP output is written in ``McapWriter``'s order (by log time across streams, ties by
  stream, ``merge_order``): each stream's pieces wait in ``_Merge`` until no message still to
  come can precede them (from a Parquet folder, the stream read next is the one whose pieces
  end earliest; from an MCAP file, the first pass gives each stream's earliest log time still to
  come after each chunk), and the merged messages are cut into the same chunks. What waits is
  a batch of each stream (Parquet), or the messages of the chunks whose time spans overlap
  (MCAP; a file whose streams come one after the other, not in time order, would have the
  earlier streams wait until the later ones catch up).
"""

from __future__ import annotations

import logging
import os
import sys
from typing import TYPE_CHECKING

import numpy as np

import gins.io
from gins.errors import InputError
from gins.io import detect_format, mcap_output, parquet_output, read_log, warn_problems, write_log
from gins.io.streams import TIME, Log, missing_streams_error

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

_NEG = int(np.iinfo(np.int64).min)   # no lower bound on a stream's log times still to come
_POS = int(np.iinfo(np.int64).max)   # no message still to come
ROWS = 1 << 14   # rows of a Parquet batch read (6 h at 100 Hz to MCAP, mimalloc: 265 MB peak, 381 MB with 1 << 16,
#                  233 MB with 1 << 13 but 4% slower)
JOIN_ROWS = 1 << 12   # rows of a stream joined before they go to a Parquet writer


def convert_log(src: str | os.PathLike, dst: str | os.PathLike, fmt: str | None = None,
                topics: dict[str, str] | None = None, streams=None, level: int = 1, rows: int | None = None,
                chunk_bytes: int = 1 << 20) -> tuple[Log, dict[str, int]]:
    """Convert a log between MCAP and a Parquet folder, a piece at a time.

    Parameters
    ----------
    src : MCAP file, Parquet folder (or one stream file)
    dst : output: an MCAP file (``fmt`` ``mcap``, the default for ``*.mcap``) or a Parquet folder
    topics : {stream: topic} overrides (MCAP input and output)
    streams : names of the streams to write (None: all); an error names those not in the log
    level : zstd level of MCAP chunks
    rows : rows per Parquet batch read (default ``ROWS``)
    chunk_bytes : MCAP output's uncompressed chunk size [bytes]

    Returns
    -------
    log : a Log without rows: source, metadata, stream metadata, problems and skipped topics of the read
    counts : {stream: rows written}, in the log's stream order
    """
    topics = topics or {}
    fmt = fmt or ("mcap" if str(dst).endswith(".mcap") else "parquet")
    if fmt not in ("mcap", "parquet"):
        raise ValueError(f"unknown format {fmt!r}")
    source = _McapSource(src, topics) if detect_format(src) == "mcap" else _ParquetSource(src, rows)
    if not source.streamable:
        log.info("%s: %s; converted whole", src, source.streamable_why)
        return convert_whole(src, dst, fmt, topics, streams, level, chunk_bytes)
    lg = source.log
    warn_problems(lg, src)
    names = list(source.names)
    if streams:
        missing = [s for s in streams if s not in names]
        if missing:
            raise missing_streams_error(lg.source, missing, "--stream", names)
        names = [s for s in names if s in streams]
    inputs = [src, *[s for s in (lg.source or "").split(",") if s]]
    if fmt == "mcap":
        with mcap_output(dst, inputs) as fh:
            _write_mcap(source, names, fh, topics, level, chunk_bytes)
    else:
        with parquet_output(dst, inputs) as folder:
            _write_parquet(source, names, folder)
    return lg, {s: source.counts.get(s, 0) for s in names}


def returning_memory_pool() -> None:
    """Have pyarrow allocate from the system's allocator, which gives freed memory back: its
    default, mimalloc, keeps it, so that a long conversion's peak crept up with the log (gins
    convert of the 6 h benchmark log to Parquet: 192 MB peak with mimalloc, 167 MB with the
    system pool, 1 h 138 MB; Parquet to MCAP 272 -> 229 MB). Set through
    ``ARROW_DEFAULT_MEMORY_POOL`` before pyarrow is imported (choosing the pool afterwards,
    ``set_memory_pool``, kept only part of the gain: 192 MB); a pool the user chose is kept.
    Process-wide: for a command's process."""
    if os.environ.get("ARROW_DEFAULT_MEMORY_POOL"):
        return
    if "pyarrow" not in sys.modules:
        os.environ["ARROW_DEFAULT_MEMORY_POOL"] = "system"
        return
    import pyarrow as pa

    pa.set_memory_pool(pa.system_memory_pool())


def convert_whole(src, dst, fmt: str | None = None, topics: dict[str, str] | None = None, streams=None,
                  level: int = 1, chunk_bytes: int = 1 << 20) -> tuple[Log, dict[str, int]]:
    """``convert_log`` with the log whole in memory (``read_log``, then ``write_log``): what a log
    that cannot be converted a piece at a time takes, and the reference of the streamed one."""
    lg = read_log(src, topics)
    if streams:
        missing = [s for s in streams if s not in lg.streams]
        if missing:
            lg.require(missing, "--stream")
        for s in list(lg.streams):
            if s not in streams:
                del lg.streams[s]
    fmt = fmt or ("mcap" if str(dst).endswith(".mcap") else "parquet")
    if fmt != "mcap" or chunk_bytes == 1 << 20:
        write_log(lg, dst, fmt, topics, inputs=[src], level=level)
    else:   # a test's small chunks
        from gins.io.mcap_log import write_mcap

        with mcap_output(dst, [src]) as fh:
            write_mcap(lg, fh, topics, level=level, chunk_bytes=chunk_bytes)
    return lg, {s: len(df) for s, df in lg.streams.items()}


# ----------------------------------------------------------------- writing
def _write_parquet(source, names: list[str], folder) -> None:
    """Each stream into ``folder/<stream>.parquet`` a row group at a time (``StreamWriter``)."""
    from gins.io.parquet import StreamWriter, stream_file, write_stream

    lg = source.log
    writers: dict[str, StreamWriter] = {}
    pending: dict[str, list] = {s: [] for s in names}   # small pieces, joined before they are written

    def write(stream: str) -> None:
        parts = pending[stream]
        pending[stream] = []
        w = writers.get(stream)
        if w is None:
            w = writers[stream] = StreamWriter(stream_file(folder, stream), **lg.stream_meta.get(stream, {}))
        w.write(parts[0] if len(parts) == 1 else {c: np.concatenate([p[c] for p in parts]) for c in parts[0]})

    def put(stream: str, cols) -> None:
        if stream not in pending:
            return
        pending[stream].append(cols)
        # an MCAP chunk holds a few rows of a 1 Hz stream: written as they come, each piece would
        # be a table of its own held until a row group is full (kilobytes each, for 2^16 rows)
        if sum(len(p[TIME]) for p in pending[stream]) >= JOIN_ROWS:
            write(stream)

    try:
        source.run(put, names=names)
        for stream in names:
            if pending[stream]:
                write(stream)
            if stream in writers:
                writers[stream].close(stream, lg.meta)   # still in writers: a failed close is aborted below
                del writers[stream]
            else:   # no rows: the file of its columns
                write_stream(stream_file(folder, stream), stream, source.sample(stream), lg.stream_meta.get(stream),
                             lg.meta)
    except BaseException:
        for w in writers.values():
            w.abort()
        raise


def _write_mcap(source, names: list[str], fh, topics: dict[str, str], level: int, chunk_bytes: int) -> None:
    """The streams as MCAP messages, merged in log-time order as they come (``_Merge``)."""
    import pandas as pd

    from gins.io.mcap_log import StreamEncoder, mcap_writer

    lg = source.log
    w = mcap_writer(fh, level=level, chunk_bytes=chunk_bytes)
    src = lg.source or "log"
    encoders, cids = {}, {}
    for stream in names:
        enc = encoders[stream] = StreamEncoder(stream, source.sample(stream), lg.stream_meta.get(stream, {}), src,
                                               source.hydrostatic(stream))
        cids[stream] = enc.open(w, topics)
    if lg.meta:
        w.add_metadata("gins", {k: str(v) for k, v in lg.meta.items()})
    merge = _Merge(w, [cids[s] for s in names])
    k_of = {s: k for k, s in enumerate(names)}

    def put(stream: str, cols) -> None:
        k = k_of.get(stream)
        if k is None:
            return
        df = cols if isinstance(cols, pd.DataFrame) else pd.DataFrame(cols, copy=False)
        rec, lt = encoders[stream].encode(df)
        merge.add(k, w.stamp(cids[stream], rec, lt), lt)

    source.run(put, merge, names)
    merge.emit([None] * len(names))
    w.finish()


class _Merge:
    """Streams' messages merged in ``McapWriter``'s order as they come, each handed to the writer
    (``add_ordered``) as soon as no message still to come can precede it.

    A stream's messages come in its own order; its merge key is the running maximum of its log
    times (``merge_order``), so its keys still to come are at least its running maximum so far
    and at least what the source knows of its log times still to come (its floor). A message of
    stream k with key x precedes every message still to come of any other stream i iff
    (x, k) < (max(running max_i, floor_i), i): those are written, the rest wait.
    """

    def __init__(self, writer, cids: list[int]):
        self.w = writer
        self.cids = cids
        n = len(cids)
        self.run_max = [_NEG] * n
        self.raw: list[list[np.ndarray]] = [[] for _ in range(n)]   # (m, L) records waiting
        self.lt: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.key: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.held_max = 0   # the most messages waiting at once (for tests)

    def add(self, k: int, raw: np.ndarray, lt: np.ndarray) -> None:
        """Messages of stream ``k`` (its next ones): records (m, L) and log times [int64 ns]."""
        if not len(lt):
            return
        key = np.maximum.accumulate(np.maximum(lt, self.run_max[k]))
        self.run_max[k] = int(key[-1])
        self.raw[k].append(raw)
        self.lt[k].append(lt)
        self.key[k].append(key)
        self.held_max = max(self.held_max, sum(len(x) for ks in self.key for x in ks))

    def bounds(self, floors: list[int | None]) -> list[tuple[int, int]]:
        """(the lowest key still to come, stream) of each stream with messages still to come
        (``floors[k]``: a lower bound of its log times still to come, None: no more), lowest first."""
        return sorted((max(self.run_max[i], f), i) for i, f in enumerate(floors) if f is not None)

    def emit(self, floors: list[int | None]) -> None:
        """Write the messages that no message still to come can precede."""
        bounds = self.bounds(floors)
        keys, raws, lts = [], [], []
        for k in range(len(self.cids)):
            key = _joined(self.key[k], np.int64)
            raw = self.raw[k][0] if len(self.raw[k]) == 1 else (np.concatenate(self.raw[k]) if self.raw[k] else None)
            lt = _joined(self.lt[k], np.int64)
            other = [b for b in bounds[:2] if b[1] != k][:1]
            if not other or not len(key):
                p = len(key)
            else:
                x, i = other[0]
                p = int(np.searchsorted(key, x, side="right" if k < i else "left"))
            keys.append(key[:p])
            raws.append(raw[:p] if raw is not None else np.zeros((0, 1), np.uint8))
            lts.append(lt[:p])
            self.key[k] = [key[p:]] if p < len(key) else []
            self.raw[k] = [raw[p:]] if p < len(key) else []
            self.lt[k] = [lt[p:]] if p < len(key) else []
        if not sum(len(x) for x in keys):
            return
        from gins.io.mcap_write import gather, merge_order

        k_o, row_o = merge_order(keys)
        starts = np.concatenate([[0], np.cumsum([len(x) for x in keys])[:-1]]).astype(np.int64)
        lt_o = np.concatenate(lts)[starts[k_o] + row_o]
        size_o = np.array([r.shape[1] for r in raws], np.int64)[k_o]
        self.w.add_ordered(gather(raws, k_o, row_o), lt_o, np.array(self.cids, np.int64)[k_o], size_o)


def _joined(parts: list[np.ndarray], dtype) -> np.ndarray:
    if not parts:
        return np.zeros(0, dtype)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


# ----------------------------------------------------------------- sources
class _ParquetSource:
    """A Parquet folder read a batch of one stream at a time: ``StreamReader``."""

    def __init__(self, path, rows: int | None = None):
        from gins.io.parquet import stream_readers

        self.path, self.rows = path, rows or ROWS
        self.readers, meta, problems = stream_readers(path)
        self.names = list(self.readers)
        self.log = Log(source=str(path), meta=meta, problems=problems,
                       stream_meta={s: dict(r.meta) for s, r in self.readers.items()})
        self.counts = {s: r.rows for s, r in self.readers.items()}
        odd = [s for s, r in self.readers.items() if not r.nulls_known]
        self.streamable = not odd
        self.streamable_why = (f"stream(s) {', '.join(odd)} may hold missing values (no statistics say otherwise), "
                               "which change the column types read") if odd else ""
        self._hydro: dict[str, bool] = {}

    def sample(self, stream: str) -> pd.DataFrame:
        return self.readers[stream].sample()

    def hydrostatic(self, stream: str) -> bool | None:
        """Whether a depth stream's depth is the hydrostatic one throughout (read by batches)."""
        if stream != "depth":
            return None
        if stream not in self._hydro:
            from gins.io.mcap_log import _depth_is_hydrostatic

            r = self.readers[stream]
            if "depth" not in r.columns or "pressure" not in r.columns:
                return True
            self._hydro[stream] = all(_depth_is_hydrostatic(df) for df in r.batches(["depth", "pressure"], self.rows))
        return self._hydro[stream]

    def _batches(self, stream: str):
        r = self.readers[stream]
        for df in r.batches(None, self.rows):
            yield df if list(df.columns) == r.columns else df[r.columns]

    def run(self, put, merge: _Merge | None = None, names=None) -> None:
        """Every stream's batches to ``put(stream, df)``; for a merge (``names``: its streams, in
        order), the stream whose messages end earliest is read next."""
        if merge is None:
            for stream in names or self.names:   # only the streams written (--stream)
                for df in self._batches(stream):
                    put(stream, df)
            return
        its = [self._batches(s) for s in names]
        floors: list[int | None] = [_NEG] * len(names)

        def load(k: int) -> None:
            df = next(its[k], None)
            if df is None:
                floors[k] = None
            else:
                put(names[k], df)

        for k in range(len(names)):
            load(k)
        merge.emit(floors)
        while any(f is not None for f in floors):
            load(merge.bounds(floors)[0][1])
            merge.emit(floors)


class _WriteFailed(Exception):
    """An error of the output raised while the input is read (the writes happen in the reader's
    callbacks): told apart from the reader's own."""

    def __init__(self, error: OSError):
        super().__init__(str(error))
        self.error = error


class _McapSource:
    """An MCAP file read a chunk at a time, twice: the first pass (stamps only) for what the
    second needs to know beforehand."""

    def __init__(self, path, topics: dict[str, str]):
        from gins.io.mcap_log import _depth_is_hydrostatic, stream_mcap_columns

        self.path, self.topics = path, topics
        self.samples: dict[str, dict[str, np.ndarray]] = {}
        self.t_log: dict[str, bool] = {}
        self._hydro: dict[str, bool] = {}
        firsts: list[dict[str, int]] = []   # per chunk: {stream: its earliest log time there}
        here: dict[str, int] = {}

        def on_piece(stream: str, cols: dict[str, np.ndarray]) -> None:
            if stream not in self.samples:
                self.samples[stream] = {c: v[:0] for c, v in cols.items() if c != "_log_time"}
            lt = cols["_log_time"]
            self.t_log[stream] = self.t_log.get(stream, False) or not np.array_equal(lt, cols[TIME])
            if stream == "depth":
                self._hydro[stream] = self._hydro.get(stream, True) and _depth_is_hydrostatic(cols)
            here[stream] = min(here.get(stream, _POS), int(lt.min()))

        def on_chunk() -> None:
            firsts.append(dict(here))
            here.clear()

        self.log = stream_mcap_columns(path, on_piece, topics, gins.io.IGNORE_CRC, on_chunk, light=True)
        self.names = list(self.log.counts)
        self.counts = dict(self.log.counts)
        self.streamable = not self.log.late
        self.streamable_why = (f"{self.log.late} messages of channels declared only by the summary of a damaged "
                               "file come after later ones") if self.log.late else ""
        # per chunk, each stream's earliest log time in the chunks after it (_POS: none)
        n = len(firsts)
        self._floor = {}
        for s in self.names:
            at = np.array([f.get(s, _POS) for f in firsts] + [_POS], np.int64)
            self._floor[s] = np.minimum.accumulate(at[::-1])[::-1][1:]   # [j]: after chunk j
        self._n = n

    def sample(self, stream: str) -> pd.DataFrame:
        import pandas as pd

        cols = dict(self.samples[stream])
        if self.t_log.get(stream):
            cols["t_log"] = np.zeros(0, np.int64)
        return pd.DataFrame(cols)

    def hydrostatic(self, stream: str) -> bool | None:
        return self._hydro.get(stream) if stream == "depth" else None

    def run(self, put, merge: _Merge | None = None, names=None) -> None:
        """Every chunk's pieces of each stream to ``put(stream, cols)`` (``t``, the decoded
        columns, ``t_log`` if the stream has one); after each chunk, ``merge`` writes what it can."""
        from gins.io.mcap_log import stream_mcap_columns

        j = [0]
        names = names or []

        def on_piece(stream: str, cols: dict[str, np.ndarray]) -> None:
            lt = cols.pop("_log_time")
            if self.t_log.get(stream):
                cols["t_log"] = lt
            try:
                put(stream, cols)
            except OSError as exc:
                raise _WriteFailed(exc) from exc

        def on_chunk() -> None:
            if merge is not None:
                at = min(j[0], self._n - 1)
                try:
                    merge.emit([None if (f := int(self._floor[s][at])) == _POS else f for s in names])
                except OSError as exc:
                    raise _WriteFailed(exc) from exc
            j[0] += 1

        try:
            second = stream_mcap_columns(self.path, on_piece, self.topics, gins.io.IGNORE_CRC, on_chunk)
        except _WriteFailed as failed:   # the output's own error: its block says "cannot write"
            raise failed.error from None
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError):
            raise   # the CLI names the file
        except OSError as exc:   # read inside the output's block: say it is the input, not "cannot write"
            raise InputError(f"{self.path}: cannot read ({exc.strerror or exc})") from None
        if second.counts != self.counts or j[0] != self._n:
            raise InputError(f"{self.path}: the file changed while it was read")
