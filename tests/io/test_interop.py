"""What gins writes, read by the official tools: the ``mcap`` reader (CRCs validated, seeking
and non-seeking) and ``mcap-ros2-support`` decoding every message."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, SeekingReader
from mcap_ros2.decoder import DecoderFactory

from gins.io import read_log, write_log
from tests.conftest import make_log

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = sorted((ROOT / "sample_logs").glob("*.mcap"))


def check_official(path: Path, decode: bool = True) -> int:
    """Read ``path`` with the official reader both ways; returns the message count."""
    with open(path, "rb") as f:
        summary = SeekingReader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.chunk_count == len(summary.chunk_indexes) > 0
    for ci in summary.chunk_indexes:
        assert ci.message_index_offsets, "a chunk without message indexes"
    assert sum(stats.channel_message_counts.values()) == stats.message_count
    starts = [ci.message_start_time for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)]
    assert starts == sorted(starts)  # chunks in time order
    counts = {}
    for cls in (SeekingReader, NonSeekingReader):
        with open(path, "rb") as f:
            r = cls(f, validate_crcs=True, decoder_factories=[DecoderFactory()] if decode else ())
            if decode:
                it = ((c, m) for _, c, m, _ in r.iter_decoded_messages(log_time_order=False))
            else:
                it = ((c, m) for _, c, m in r.iter_messages(log_time_order=False))
            last, n, per = -1, 0, {}
            for c, m in it:
                if cls is NonSeekingReader:  # a streaming reader sees log-time order
                    assert m.log_time >= last
                    last = m.log_time
                per[c.id] = per.get(c.id, 0) + 1
                n += 1
        assert per == stats.channel_message_counts
        counts[cls.__name__] = n
    assert counts["SeekingReader"] == counts["NonSeekingReader"] == stats.message_count
    return stats.message_count


def test_write_log_output(tmp_path):
    lg = make_log(300)
    p = tmp_path / "x.mcap"
    write_log(lg, p)
    assert check_official(p) == sum(len(d) for d in lg.streams.values())


def test_convert_and_simulate_outputs(tmp_path, run):
    code, _, err = run("simulate", "trolley-line", "-o", tmp_path / "sim.mcap", "--duration", 60)
    assert code == 0, err
    check_official(tmp_path / "sim.mcap")
    code, _, err = run("convert", tmp_path / "sim.mcap", tmp_path / "pq")
    assert code == 0, err
    code, _, err = run("convert", tmp_path / "pq", tmp_path / "back.mcap")
    assert code == 0, err
    n = check_official(tmp_path / "back.mcap")
    assert n == sum(len(d) for d in read_log(tmp_path / "sim.mcap").streams.values())


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_sample_logs(path):
    """Every bundled log: message indexes, statistics, CRCs; decoded in full except the big bench."""
    big = path.stat().st_size > 5e6
    n = check_official(path, decode=not big)
    lg = read_log(path)
    assert not lg.problems
    assert sum(len(d) for d in lg.streams.values()) == n


def test_non_monotonic_stream_keeps_its_order(tmp_path):
    """A stream whose stamps go back is written in its own order (round trip exact), the file
    still merged by running maximum."""
    lg = make_log(50)
    t = lg["mag"]["t"].to_numpy().copy()
    t[10], t[11] = t[11], t[10]
    lg["mag"]["t"] = t
    p = tmp_path / "x.mcap"
    write_log(lg, p)
    back = read_log(p)
    assert np.array_equal(back["mag"]["t"].to_numpy(), t)


REAL = ROOT.parent / "shared" / "realdata"
IMPORTS = [("seaglider", "seaglider-sg167/p1670093.nc"), ("ulog", "px4-ulog/sample_log_small.ulg"),
           ("rosbag", "ros1-husky/test1.bag"),
           ("slocum", "slocum-dbdreader/amadeus-2014-204-05-000.dbd", "slocum-dbdreader/amadeus-2014-204-05-000.ebd")]


def test_align_and_process_outputs(tmp_path, run):
    """gins align's file and gins process --mcap's solution, read by the official tools."""
    code, _, err = run("simulate", "trolley-line", "-o", tmp_path / "sim.mcap", "--duration", 60)
    assert code == 0, err
    code, _, err = run("align", tmp_path / "sim.mcap", "-o", tmp_path / "al.mcap")
    assert code == 0, err
    assert check_official(tmp_path / "al.mcap") == sum(len(d) for d in read_log(tmp_path / "al.mcap").streams.values())
    code, _, err = run("process", tmp_path / "al.mcap", "-p", ROOT / "calibration" / "estimated.toml",
                       "-o", tmp_path / "nav", "--filter", "ekf", "--mcap", tmp_path / "nav.mcap")
    assert code == 0, err
    assert check_official(tmp_path / "nav.mcap") > 0


@pytest.mark.parametrize("args", IMPORTS, ids=lambda a: a[0])
def test_importer_outputs(tmp_path, run, args):
    """Every importer's file (on the real logs; skipped where absent), read by the official tools."""
    kind, *files = args
    paths = [REAL / f for f in files]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"{paths[0]} not found")
    pytest.importorskip({"seaglider": "scipy", "ulog": "pyulog", "rosbag": "rosbags", "slocum": "dbdreader"}[kind])
    code, _, err = run("import", kind, *paths, "-o", tmp_path / "o.mcap")
    assert code == 0, err
    n = check_official(tmp_path / "o.mcap")
    assert n == sum(len(d) for d in read_log(tmp_path / "o.mcap").streams.values())
