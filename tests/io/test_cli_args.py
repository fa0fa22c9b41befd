"""Fuzzed command lines for the I/O commands (info, convert, simulate, import): every one
ends in success or a usage/input error (exit 2, one line), never an internal error.
(No NUL bytes: a command line cannot carry them.)"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

import click
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from gins.cli.main import cli
from gins.io import write_log
from tests.conftest import make_log

ROOT = Path(__file__).resolve().parents[2]
COMMANDS = [("info",), ("convert",), ("simulate",), ("import", "seaglider"), ("import", "slocum")]


def _command(path: tuple[str, ...]) -> click.Command:
    cmd = cli
    ctx = click.Context(cli)
    for p in path:
        cmd = cmd.get_command(ctx, p)  # the group is lazy: commands load on first use
    return cmd


def _options(path) -> list[str]:
    return [o for p in _command(path).params if isinstance(p, click.Option) for o in p.opts]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("args")
    write_log(make_log(40), d / "in.mcap")
    write_log(make_log(40), d / "in_pq")
    (d / "junk.nc").write_bytes(b"CDF\x01junk")
    return d


def _values(d: Path) -> list[str]:
    return ["", "0", "-1", "1", "3", "1e308", "-1e308", "nan", "inf", "-inf", "abc", "imu=/imu", "=", "imu=",
            "ahrs=x", "2026-13-45", "x" * 300, str(d / "in.mcap"), str(d / "in_pq"), str(d / "junk.nc"),
            str(d / "nope.mcap"), str(d / "out.mcap"), str(d / "out_pq"), str(d / "in.mcap" / "sub.mcap"),
            str(d / "deep" / ".." / "out2.mcap"), "/proc/self/mem", "/", str(ROOT / "calibration" / "sim-truth.toml"),
            "glider-sawtooth", "glider-noimu", "trolley-line", "static-bench"]


@settings(max_examples=200, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_command_lines(files, run, data):
    path = data.draw(st.sampled_from(COMMANDS))
    values = _values(files)
    tokens = st.one_of(st.sampled_from(values), st.sampled_from(_options(path)))
    base = {  # a valid command line, most of the time, that the fuzzed tokens follow
        "info": [str(files / "in.mcap")],
        "convert": [str(files / "in.mcap"), str(files / "o.mcap")],
        "simulate": ["trolley-line", "-o", str(files / "s.mcap"), "--duration", "5"],
        "seaglider": [str(files / "junk.nc"), "-o", str(files / "o.mcap")],
        "slocum": [str(files / "x.dbd"), "-o", str(files / "o.mcap")],
    }[path[-1]] if data.draw(st.booleans()) else []
    pairs = st.tuples(st.sampled_from(_options(path)), st.sampled_from(values)).map(list)
    extra = data.draw(st.lists(st.one_of(pairs, tokens.map(lambda t: [t])), max_size=4))
    args = [*path, *base, *(t for group in extra for t in group)]
    if path == ("simulate",):  # keep the simulations short: a bounded duration unless fuzzed in
        args += ["--duration", data.draw(st.sampled_from(["5", "0.5", "-3", "nan", "1e12", "inf"]))]
    with contextlib.chdir(files):  # a fuzzed relative output path ("0", "glider-sawtooth") lands here
        code, out, err = run(*args)
    event(f"{path[-1]} exit {code}")
    assert code in (0, 2), (args, err)
    assert "internal error" not in err and "Traceback" not in err, (args, err)
    if code == 2 and not (err.startswith(("Usage:", "Error: ")) or "\nError: " in err):   # not click's usage error:
        # one error line, the last, what was read and lost said before it
        lines = err.strip().splitlines()
        assert lines and lines[-1].startswith("gins: error: "), (args, err)
        assert sum(ln.startswith("gins: error:") for ln in lines) == 1, (args, err)
        assert not any(ln.startswith("gins: internal error") for ln in lines), (args, err)


@pytest.mark.parametrize("args", [
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "nan"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "1e12"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "5", "--imu-rate", "inf"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "5", "--imu-rate", "1e9"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "5", "--dropout", "nan"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "5", "--start-lat", "nan"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "5", "--start-lat", "95"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "5", "--truth-rate", "-1"],
    ["simulate", "trolley-line", "-o", "{d}/s.mcap", "--duration", "5", "--clock-delay", "mag=nan"],
    ["info", "{d}/in.mcap", "--gap-factor", "nan"],
    ["info", "{d}/in.mcap", "--gap-factor", "-1"],
    ["info", "{d}/" + "x" * 300 + ".mcap"],
    ["convert", "{d}/in.mcap", "{d}/" + "x" * 300 + ".mcap"],
    ["import", "slocum", "{d}/" + "x" * 300 + ".dbd", "-o", "{d}/o.mcap"],
    ["import", "seaglider", "{d}/" + "x" * 300 + ".nc", "-o", "{d}/o.mcap"],
    ["pipeline", "x" * 300],   # once an internal error (OSError: File name too long)
])
def test_bad_values_refused(files, run, args):
    code, _, err = run(*[a.format(d=files) for a in args])
    assert code == 2, err
    assert err.startswith(("gins: error:", "Usage:")) and "internal error" not in err, err



@pytest.mark.parametrize("args", [["convert", "{d}/in.mcap", "{loop}/out_pq"], ["convert", "{d}/in.mcap", "{loop}"],
                                  ["align", "{d}/in.mcap", "-o", "{loop}/a.parquet"]])
def test_an_output_in_a_loop_of_links_is_refused(files, tmp_path, run, args):
    """A loop of links: once an internal error (pathlib's resolve raises it as a RuntimeError up to
    Python 3.12, from the OSError ELOOP); now one line naming the path, exit 2, nothing written."""
    (tmp_path / "a").symlink_to("b")
    (tmp_path / "b").symlink_to("a")
    code, _, err = run(*[a.format(d=files, loop=tmp_path / "a") for a in args])
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gins: error: {tmp_path / 'a'}"), err
    assert lines[0].endswith(os.strerror(errno.ELOOP)), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


# ------------------------------------------- the commands that read logs and write results
OTHER_COMMANDS = [("align",), ("process",), ("pipeline",), ("calibrate", "allan"), ("calibrate", "mag"),
                  ("report",), ("export", "og1"), ("batch",), ("import", "rosbag"), ("import", "ulog")]


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    """A short simulated log, it aligned, a process output (with the solution the report reads)."""
    from click.testing import CliRunner

    d = tmp_path_factory.mktemp("mission")
    runner = CliRunner()
    for args in (["simulate", "trolley-line", "-o", d / "sim.mcap", "--duration", "60", "--seed", "1"],
                 ["align", d / "sim.mcap", "-o", d / "al.mcap"],
                 ["process", d / "al.mcap", "-p", ROOT / "calibration" / "estimated.toml", "-o", d / "nav",
                  "--filter", "ekf"]):
        res = runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)
        assert res.exit_code == 0, res.stderr
    (d / "junk.bag").write_bytes(b"#ROSBAG V2.0\njunk")
    (d / "junk.ulg").write_bytes(b"ULog\x01\x12\x35junk")
    (d / "logs").mkdir()
    (d / "logs" / "a.mcap").write_bytes((d / "sim.mcap").read_bytes())
    return d


@settings(max_examples=120, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_command_lines_of_the_other_commands(mission, run, data):
    """Every command (align, process, pipeline, calibrate, report, export, batch, the bag and ULog
    importers) on fuzzed options and values: success, or a usage/input error (exit 2, one line)."""
    d = mission
    path = data.draw(st.sampled_from(OTHER_COMMANDS))
    prof = str(ROOT / "calibration" / "estimated.toml")
    values = [*_values(d), str(d / "sim.mcap"), str(d / "al.mcap"), str(d / "nav"), str(d / "nav" / "nav.parquet"),
              prof, str(d / "logs"), str(d / "junk.bag"), str(d / "junk.ulg"), "ekf", "dr", "ekf-rk4", "kf-rk4",
              "ekf,dr", "2", "0.5", "-90", "400", "1,2", "model", "flu", "frd", "north", "gps", "none"]
    base = {
        "align": [str(d / "sim.mcap"), "-o", str(d / "o_al.mcap")],
        "process": [str(d / "al.mcap"), "-p", prof, "-o", str(d / "o_nav"), "--filter", "ekf"],
        "pipeline": [str(d / "sim.mcap"), "-p", prof, "-o", str(d / "o_pipe"), "--filters", "dr"],
        "allan": [str(d / "sim.mcap"), "-o", str(d / "o_allan.toml")],
        "mag": [str(d / "sim.mcap"), "-o", str(d / "o_mag.toml")],
        "report": [str(d / "nav"), "--reference", str(d / "sim.mcap"), "-o", str(d / "o_rep")],
        "og1": [str(d / "nav"), "-o", str(d / "o.nc")],
        "batch": [str(d / "logs"), "-p", prof, "-o", str(d / "o_batch"), "--filters", "ekf"],
        "rosbag": [str(d / "junk.bag"), "-o", str(d / "o_bag.mcap")],
        "ulog": [str(d / "junk.ulg"), "-o", str(d / "o_ulog.mcap")],
    }[path[-1]] if data.draw(st.booleans()) else []
    opts = _options(path)
    tokens = st.one_of(st.sampled_from(values), st.sampled_from(opts))
    pairs = st.tuples(st.sampled_from(opts), st.sampled_from(values)).map(list)
    extra = data.draw(st.lists(st.one_of(pairs, tokens.map(lambda t: [t])), max_size=3))
    args = [*path, *base, *(t for group in extra for t in group)]
    with contextlib.chdir(d):  # a fuzzed relative output path lands here
        code, out, err = run(*args)
    event(f"{path[-1]} exit {code}")
    assert code in ((0, 1, 2) if path == ("batch",) else (0, 2)), (args, err)   # batch: 1 when an input failed
    assert "internal error" not in err and "Traceback" not in err, (args, err)
    if code == 2 and not (err.startswith(("Usage:", "Error: ")) or "\nError: " in err):   # not click's usage error:
        # one error line, the last, what was read and lost said before it
        lines = err.strip().splitlines()
        assert lines and lines[-1].startswith("gins: error: "), (args, err)
        assert all(ln.startswith(("gins: warning: ", "gins: error: ")) for ln in lines), (args, err)
        assert sum(ln.startswith("gins: error:") for ln in lines) == 1, (args, err)
        assert not any(ln.startswith("gins: internal error") for ln in lines), (args, err)
    assert (d / "sim.mcap").read_bytes() == (d / "logs" / "a.mcap").read_bytes(), args   # never an input


def test_a_mission_of_which_no_dive_could_be_read_is_one_error_line(tmp_path, run):
    """gins pipeline on Seaglider dives that all fail: each failure a warning, then one error line
    (each was an error line before, then the final one: several errors for one failed command)."""
    for name in ("p1670093.nc", "p1670094.nc"):
        (tmp_path / name).write_bytes(b"CDF\x01garbage")
    code, _, err = run("pipeline", tmp_path, "-o", tmp_path.parent / (tmp_path.name + "-out"))
    lines = err.strip().splitlines()
    assert code == 2, err
    assert [ln for ln in lines if ln.startswith("gins: error:")] == [lines[-1]], err
    assert lines[-1] == f"gins: error: {tmp_path}: no dive of the mission could be processed"
    assert sum("p16700" in ln and "failed:" in ln and ln.startswith("gins: warning:") for ln in lines) == 2, err
    assert not (tmp_path.parent / (tmp_path.name + "-out")).exists()
