"""Bad input names its file first: ``gins: error: FILE: what is wrong``, one line (after any warnings), exit 2."""

from __future__ import annotations

from pathlib import Path

from gins.io import write_log
from tests.conftest import make_log, one_line_error

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "calibration" / "estimated.toml"


def test_process_without_an_imu_names_the_file(tmp_path, run):
    """An INS filter asked for on a log without an IMU (review: the message began 'the ekf-rk4 filter
    needs stream(s) imu', the file last)."""
    lg = make_log(60)
    for name in ("imu", "mag", "truth"):
        del lg.streams[name]
    src = tmp_path / "noimu.mcap"
    write_log(lg, src)
    err = one_line_error(run, "process", src, "-p", PROFILE, "-o", tmp_path / "nav", "--filter", "ekf-rk4")
    assert err.startswith(f"gins: error: {src}: "), err
    assert "needs stream(s) imu" in err
    assert not (tmp_path / "nav").exists()


def test_calibrate_allan_without_the_stream_names_the_file(tmp_path, run):
    lg = make_log(60)
    del lg.streams["imu"]
    src = tmp_path / "noimu.mcap"
    write_log(lg, src)
    err = one_line_error(run, "calibrate", "allan", src, "-o", tmp_path / "p.toml")
    assert err.startswith(f"gins: error: {src}: "), err


def test_simulate_to_a_parquet_file_names_it(tmp_path, run):
    out = tmp_path / "x.parquet"
    err = one_line_error(run, "simulate", "trolley-line", "-o", out, "--duration", "5")
    assert err.startswith(f"gins: error: {out}: "), err
    assert not out.exists()


def test_align_bad_max_gap_is_a_usage_error(tmp_path, run):
    """An option's value is not a file's problem: click's usage error names the option (exit 2)."""
    src = tmp_path / "in.mcap"
    write_log(make_log(40), src)
    for opt in ("--max-gap", "--max-lag"):
        code, _, err = run("align", src, "-o", tmp_path / "a.mcap", opt, "0")
        assert code == 2 and f"'{opt}'" in err and "Traceback" not in err, err
    assert not (tmp_path / "a.mcap").exists()
