"""MCAP reading and writing: interoperability, round trips, damaged files."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from mcap_ros2.writer import Writer as Ros2Writer

from gins.errors import InputError
from gins.io import Log, read_log, write_log
from gins.io.ros2_msgs import schema_text
from tests.conftest import T0


def _frames_equal(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns)
    for c in a.columns:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        assert x.dtype == y.dtype, c
        if x.dtype.kind == "f":
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), c  # bit-exact, NaNs too
        else:
            assert np.array_equal(x, y), c


def _write_foreign(path, frames):
    """A file written by mcap-ros2-support with the given frame_ids, round-robin."""
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        imu = w.register_msgdef("sensor_msgs/msg/Imu", schema_text("sensor_msgs/msg/Imu"))
        mag = w.register_msgdef("sensor_msgs/msg/MagneticField", schema_text("sensor_msgs/msg/MagneticField"))
        other = w.register_msgdef("std_msgs/msg/String", "string data\n")
        rows = []
        for i in range(40):
            t = T0 + i * 10_000_000
            fid = frames[i % len(frames)]
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            msg = {"header": {"stamp": stamp, "frame_id": fid},
                   "angular_velocity": {"x": i * 0.1, "y": -i * 0.2, "z": 1.0 + i},
                   "linear_acceleration": {"x": 0.0, "y": 0.5, "z": 9.8 + i * 1e-3}}
            w.write_message("/imu", imu, msg, log_time=t + 5, publish_time=t + 5, sequence=i)
            w.write_message("/mag", mag, {"header": {"stamp": stamp, "frame_id": fid[::-1]},
                                          "magnetic_field": {"x": 2e-5, "y": -i * 1e-7, "z": 4e-5}},
                            log_time=t, publish_time=t, sequence=i)
            w.write_message("/chatter", other, {"data": "hi" * i}, log_time=t, publish_time=t)
            rows.append((t, i))
        w.finish()
    return rows


def test_reads_file_written_by_mcap_ros2(tmp_path):
    path = tmp_path / "foreign.mcap"
    rows = _write_foreign(path, ["imu", "imu_link_long_name", "", "a/b"])
    lg = read_log(path)
    imu, mag = lg["imu"], lg["mag"]
    assert len(imu) == len(mag) == 40
    t = np.array([r[0] for r in rows])
    i = np.array([r[1] for r in rows], dtype=float)
    assert np.array_equal(imu["t"], t)
    assert np.array_equal(imu["t_log"], t + 5)  # log_time differs from the stamp: kept
    assert np.array_equal(imu["gyro_x"], i * 0.1) and np.array_equal(imu["gyro_z"], 1.0 + i)
    assert np.array_equal(imu["accel_z"], 9.8 + i * 1e-3)
    assert np.array_equal(mag["mag_y"], -i * 1e-7) and "t_log" not in mag
    assert lg.stream_meta["imu"]["frame_id"] == "imu"
    assert lg.skipped["/chatter"]["count"] == 40


def test_our_file_read_by_mcap_ros2(tmp_path, small_log):
    path = tmp_path / "ours.mcap"
    write_log(small_log, path)
    got: dict[str, list] = {}
    for m in read_ros2_messages(str(path)):
        got.setdefault(m.channel.topic, []).append(m.ros_msg)
    imu = small_log["imu"]
    assert [m.angular_velocity.y for m in got["/imu"]] == imu["gyro_y"].tolist()
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got["/imu"]] == imu["t"].tolist()
    gps = small_log["gps"]
    assert [m.latitude for m in got["/gps"]] == gps["lat"].tolist()
    assert [m.status.status for m in got["/gps"]] == gps["fix"].tolist()
    assert [m.fluid_pressure for m in got["/pressure"]] == small_log["depth"]["pressure"].tolist()
    assert [m.count for m in got["/truth"]] == small_log["truth"]["count"].tolist()
    # the summary and index are there and consistent
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == sum(len(d) for d in small_log.streams.values())
    assert summary.chunk_indexes and len(summary.channels) == len(small_log.streams)
    assert {c.topic for c in summary.channels.values()} >= {"/imu", "/mag", "/gps", "/ahrs", "/pressure", "/speed"}


def test_mcap_parquet_mcap_bit_exact(tmp_path, small_log):
    a, pq, b = tmp_path / "a.mcap", tmp_path / "pq", tmp_path / "b.mcap"
    write_log(small_log, a)
    la = read_log(a)
    write_log(la, pq)
    lp = read_log(pq)
    write_log(lp, b)
    lb = read_log(b)
    assert set(la.streams) == set(lp.streams) == set(lb.streams)
    for s in la.streams:
        _frames_equal(la[s], lp[s])
        _frames_equal(la[s], lb[s])
    # the message payloads themselves are identical
    def payloads(p):
        with open(p, "rb") as f:
            return {(c.topic, m.log_time): m.data for _, c, m in make_reader(f).iter_messages()}
    assert payloads(a) == payloads(b)


def test_parquet_metadata_and_names(tmp_path, small_log):
    out = tmp_path / "pq"
    write_log(small_log, out)
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"{s}.parquet" for s in small_log.streams)
    import pyarrow.parquet as pq

    md = json.loads(pq.read_schema(out / "imu.parquet").metadata[b"gins"])
    assert md["stream"] == "imu" and md["units"]["gyro_x"] == "rad/s" and md["units"]["t"] == "ns"
    assert pq.ParquetFile(out / "imu.parquet").metadata.row_group(0).column(0).compression == "ZSTD"


def test_truncated_mid_chunk(tmp_path):
    lg = Log()
    n = 20000
    t = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    lg.add("imu", pd.DataFrame({"t": t, **{c: np.arange(n, dtype=float) for c in
                                            ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]}}))
    full = tmp_path / "full.mcap"
    write_log(lg, full)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(None) if False else _nullcontext():
        back = read_log(cut, warn=False)
    got = back["imu"]
    assert 0 < len(got) < n
    assert np.array_equal(got["gyro_x"].to_numpy(), np.arange(len(got), dtype=float))  # intact prefix
    assert any("truncated" in p and "cut.mcap" in p for p in back.problems)


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_truncated_cli_warns(tmp_path, run, small_log):
    full = tmp_path / "full.mcap"
    write_log(small_log, full)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    code, out, err = run("info", cut)
    assert code == 0
    assert "truncated" in err and "cut.mcap" in err and "bytes lost" in err


MAGIC = b"\x89MCAP0\r\n"
_NOTHING = {   # MCAP files of which no record can be read, and the one-line reason gins gives
    "magic-only": (MAGIC, "no readable record: the file holds only the MCAP magic bytes"),
    "cut-record-header": (MAGIC + b"\x01\x00", "no readable record in the 2 bytes after the MCAP magic"),
    "random-bytes": (MAGIC + np.random.default_rng(15).bytes(5000),
                     "no readable record in the 5000 bytes after the MCAP magic"),
}


@pytest.mark.parametrize("content", [b"", b"hello world, not a log", b"\x89MCA"])
def test_bad_files_clear_errors(tmp_path, run, content):
    p = tmp_path / "bad.mcap"
    p.write_bytes(content)
    code, out, err = run("info", p)
    assert code == 2 and "Traceback" not in err
    assert err.strip().splitlines() == [f"gins: error: {p}: not an MCAP file or a Parquet folder"]


def _official_empty(path) -> None:
    """An MCAP file without messages as the official writer makes it (header, data end, summary, footer)."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        w.finish()


def test_structurally_valid_empty_mcap_is_an_empty_log(tmp_path, run):
    p = tmp_path / "empty.mcap"
    _official_empty(p)
    lg = read_log(p, warn=False)
    assert lg.streams == {} and lg.problems == []
    code, out, err = run("info", p, "--json")
    assert code == 0 and err == "" and json.loads(out)["streams"] == {}
    code, _, err = run("convert", p, tmp_path / "again.mcap")
    assert code == 0, err
    with open(tmp_path / "again.mcap", "rb") as f:   # an empty log, written as a valid empty MCAP
        assert make_reader(f).get_summary().statistics.message_count == 0


def test_damage_that_leaves_no_message_is_an_error(tmp_path, run):
    """A damaged file of which records but no message could be read (here: cut right after its
    header, as a glider losing power at once leaves it) is an error naming the damage; the same
    empty log intact (a footer, no messages lost) is read."""
    p = tmp_path / "empty.mcap"
    _official_empty(p)
    data = p.read_bytes()
    header_end = 8 + 9 + int.from_bytes(data[9:17], "little")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:header_end])
    with pytest.raises(InputError, match="no message could be read: the file is truncated: the file ends at byte"):
        read_log(cut)
    code, _, err = run("info", cut)
    assert code == 2
    assert err.strip().splitlines() == [f"gins: error: {cut}: no message could be read: the file is truncated: "
                                        "the file ends at byte "
                                        f"{header_end}, before its data end and summary (cut at a record's end)"]


@pytest.mark.parametrize("name", sorted(_NOTHING))
def test_nothing_readable_is_an_error(tmp_path, name):
    content, reason = _NOTHING[name]
    p = tmp_path / f"{name}.mcap"
    p.write_bytes(content)
    with pytest.raises(InputError) as exc:
        read_log(p)
    assert str(exc.value).startswith(f"{p}: {reason}")
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("args", [["info"], ["convert", "{out}.mcap"], ["convert", "{out}"],
                                  ["align", "-o", "{out}"], ["process", "-p", "{prof}", "-o", "{out}"],
                                  ["pipeline", "-o", "{out}"], ["calibrate", "allan", "-o", "{out}.toml"],
                                  ["calibrate", "mag", "-o", "{out}.toml"]], ids=lambda a: "-".join(a[:2]))
def test_nothing_readable_is_exit_2_for_every_command(tmp_path, run, args):
    """Every command that reads a log: one line naming the file and why, exit 2, no output."""
    content, reason = _NOTHING["random-bytes"]
    p = tmp_path / "bad.mcap"
    p.write_bytes(content)
    prof = os.path.join(os.path.dirname(__file__), "..", "..", "calibration", "estimated.toml")
    out = tmp_path / "out"
    cmd = [args[0], *([p] if args[0] != "calibrate" else [args[1], p])]
    cmd += [a.format(out=out, prof=prof) for a in (args[1:] if args[0] != "calibrate" else args[2:])]
    code, stdout, err = run(*cmd)
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gins: error: {p}: {reason}"), err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["bad.mcap"]   # nothing written


def test_missing_and_empty(tmp_path, run):
    code, _, err = run("info", tmp_path / "nope.mcap")
    assert code == 2 and "no such file" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run("info", empty)
    assert code == 2 and "no <stream>.parquet" in err
    with pytest.raises(InputError):
        read_log(empty)


def test_info_json(tmp_path, run):
    lg = Log()
    t = T0 + np.arange(100, dtype=np.int64) * 10_000_000
    t = np.concatenate([t[:50], t[49:50], t[50:60], t[70:]])  # a duplicate and a gap
    t[10], t[11] = t[11], t[10]  # one stamp out of order
    lg.add("mag", pd.DataFrame({"t": t, "mag_x": 1.0, "mag_y": 2.0, "mag_z": 3.0}))
    p = tmp_path / "x.mcap"
    write_log(lg, p)
    code, out, _ = run("info", p, "--json")
    assert code == 0
    d = json.loads(out)["streams"]["mag"]
    assert d["topic"] == "/mag" and d["type"] == "sensor_msgs/msg/MagneticField"
    assert d["count"] == len(t) and d["duplicates"] == 1 and d["non_monotonic"] == 1
    assert abs(d["rate_hz"] - 100) < 1e-9
    assert len(d["gaps"]) == 1 and abs(d["gaps"][0]["duration_s"] - 0.11) < 1e-9


def test_convert_cli_and_no_overwrite(tmp_path, run, small_log):
    src = tmp_path / "in.mcap"
    write_log(small_log, src)
    before = src.read_bytes()
    code, out, err = run("convert", src, tmp_path / "pq")
    assert code == 0, err
    code, out, err = run("convert", tmp_path / "pq", tmp_path / "back.mcap")
    assert code == 0, err
    code, _, err = run("convert", src, src)
    assert code == 2 and "overwrite" in err
    code, _, err = run("convert", tmp_path / "pq", tmp_path / "pq")
    assert code == 2 and "overwrite" in err
    assert src.read_bytes() == before
    back = read_log(tmp_path / "back.mcap")
    for s in small_log.streams:
        assert np.array_equal(back[s]["t"], small_log[s]["t"])
    # no temporary files left behind
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_topic_override(tmp_path, run, small_log):
    p = tmp_path / "t.mcap"
    write_log(small_log, p, topics={"imu": "/imu/data_raw"})
    lg = read_log(p, warn=False)
    assert lg.stream_meta["imu"]["topic"] == "/imu/data_raw" and "imu" in lg  # channel metadata names it
    foreign = tmp_path / "f.mcap"
    _write_foreign(foreign, ["x"])
    shutil.copy(foreign, tmp_path / "g.mcap")
    code, out, _ = run("info", tmp_path / "g.mcap", "--topic", "gyro=/imu", "--json")
    assert "gyro" in json.loads(out)["streams"]


def test_entry_point_installed():
    import subprocess

    res = subprocess.run(["gins", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and "gins" in res.stdout


def test_depth_round_trips_whatever_law_made_it(tmp_path):
    """A vendor's depth (latitude- and density-corrected, not the nominal hydrostatic law) survives
    MCAP exactly (as a table message); a hydrostatic one stays a FluidPressure."""
    from gins.units import depth_to_pressure

    t = np.arange(50, dtype=np.int64) * 1_000_000_000 + 1_700_000_000 * 1_000_000_000
    d = np.linspace(0.0, 990.0, 50)
    for name, p, kind in (("vendor", depth_to_pressure(d * 1.003), "gins_msgs"),
                          ("hydro", depth_to_pressure(d), "sensor_msgs/msg/FluidPressure")):
        lg = Log()
        lg.add("depth", pd.DataFrame({"t": t, "depth": d, "pressure": p}))
        write_log(lg, tmp_path / f"{name}.mcap")
        back = read_log(tmp_path / f"{name}.mcap")["depth"]
        np.testing.assert_array_equal(back["pressure"].to_numpy(), p)
        np.testing.assert_allclose(back["depth"].to_numpy(), d, rtol=0, atol=1e-9 if name == "vendor" else 1e-6)
        with open(tmp_path / f"{name}.mcap", "rb") as f:
            schemas = [s.name for s in make_reader(f).get_summary().schemas.values()]
        assert any(kind in s for s in schemas), schemas
