"""``gins pipeline`` refuses what it cannot run before it writes anything: a malformed hold-out
window, an unknown filter, a profile without what the filters need."""

from __future__ import annotations

from pathlib import Path

import pytest

from gins.io import write_log
from gins.sim import simulate


@pytest.fixture(scope="module")
def log_path(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("pipeline-args") / "log.mcap"
    write_log(simulate("trolley-line", duration=20, seed=3), p)
    return p


@pytest.mark.parametrize("args, message", [
    (["--holdout-gps", "abc"], "expected T0:T1"),
    (["--filters", "ekf,bogus"], "unknown filter"),
    (["-p", "{tmp}/noimu.toml"], "{tmp}/noimu.toml: profile lacks [imu.gyro]"),
    (["--heading-aiding", "ahrs", "{noahrs}"], "the log has no ahrs stream"),
])
def test_refused_before_any_output(log_path, tmp_path, run, args, message):
    (tmp_path / "noimu.toml").write_text('[flight]\naoa_deg = 2.0\n')
    lg = simulate("trolley-line", duration=20, seed=3)
    del lg.streams["ahrs"]
    write_log(lg, tmp_path / "noahrs.mcap")
    out = tmp_path / "out"
    argv = [a.format(tmp=tmp_path, noahrs=tmp_path / "noahrs.mcap") for a in args]
    code, _, err = run("pipeline", *(argv[-1:] if "{noahrs}" in args else [log_path]), "-o", out,
                       *(argv[:-1] if "{noahrs}" in args else argv))
    assert code == 2
    assert message.format(tmp=tmp_path) in err and "Traceback" not in err
    assert not out.exists()   # neither OUT/aligned nor an empty OUT/nav left behind


def test_process_names_the_profile(log_path, tmp_path, run):
    (tmp_path / "noimu.toml").write_text('[flight]\naoa_deg = 2.0\n')
    code, _, err = run("process", log_path, "-p", tmp_path / "noimu.toml", "-o", tmp_path / "nav")
    assert code == 2
    want = f"gins: error: {tmp_path / 'noimu.toml'}: profile lacks [imu.gyro] / [imu.accel] noise constants"
    assert err.strip() == want
    assert not (tmp_path / "nav").exists()
