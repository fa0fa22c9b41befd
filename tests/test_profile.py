"""Profiles: the schema refuses bad values by key and value, accepts the documented keys, never crashes."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gins import profile
from gins.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["default-mems.toml", "estimated.toml", "sim-truth.toml"])
def test_bundled_profiles_load(name, caplog):
    with caplog.at_level(logging.WARNING, logger="gins"):
        p = profile.load(ROOT / "calibration" / name)
    assert "mag" in p and caplog.records == []


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "x.toml"
    p.write_text(text)
    return p


def test_flight_only_profile_is_valid(tmp_path):
    assert profile.load(_write(tmp_path, "[flight]\naoa_deg = 2.5\n")) == {"flight": {"aoa_deg": 2.5}}


def test_navigation_keys_are_accepted(tmp_path, caplog):
    text = """
[aiding]
heading_std_deg = 1.0
speed_std = 0.02
depth_std = 0.05
tilt_dynamic_std = 0.03
gps_std = 3.0
current_rw = 1e-4
current_std = 0.1
speed_scale_std = 0.05
speed_scale_rw = 1e-5
heading_bias_std_deg = 2.0
pitch_std_deg = 0.2
roll_std_deg = 0.2
surface_drift_std = 0.0
[flight]
aoa_deg = -1.5
hd_a = 0.0036
hd_b = 0.0098
hd_c = 9.8e-6
rho0 = 1027.5
depth_rate_window_s = 30
min_pitch_deg = 5
[mag]
declination_deg = -11.4
soft_iron = [[1.06, 0.03, -0.02], [0.03, 0.95, 0.015], [-0.02, 0.015, 1.02]]
mount = "frd"
"""
    with caplog.at_level(logging.WARNING, logger="gins"):
        p = profile.load(_write(tmp_path, text))
    assert p["mag"]["declination_deg"] == -11.4 and p["flight"]["rho0"] == 1027.5
    assert caplog.records == []


BAD = [
    ("[imu.gyro]\nK3 = -1.0\n", "imu.gyro.K3 = -1.0: must be positive"),
    ('[imu.gyro]\nK3 = "abc"\n', 'imu.gyro.K3 = "abc": must be a number'),
    ("[imu.gyro]\nK3 = nan\n", "imu.gyro.K3 = nan: must be a finite number"),
    ("[imu.gyro]\nK3 = [1e-4, 1e-4]\n", "imu.gyro.K3 = [0.0001, 0.0001]: must have 3 values (x, y, z), got 2"),
    ("[imu.gyro]\nK3 = [1e-4, -1e-4, 1e-4]\n", "imu.gyro.K3 = [0.0001, -0.0001, 0.0001]: must be positive"),
    ("[imu.accel]\nT = 0\n", "imu.accel.T = 0: must be positive"),
    ("[imu.accel]\nK2 = -1e-5\n", "imu.accel.K2 = -1e-05: must not be negative"),
    ("[imu.accel]\nK1 = true\n", "imu.accel.K1 = true: must be a number"),
    ("[imu.accel]\nK1 = inf\n", "imu.accel.K1 = inf: must be a finite number"),
    ("[mag]\nnoise_T = 0.0\n", "mag.noise_T = 0.0: must be positive"),
    ("[mag]\nsoft_iron = [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]\n", "must be symmetric"),
    ("[mag]\nsoft_iron = [[1, 0, 0], [0, -1, 0], [0, 0, 1]]\n", "must be positive definite"),
    ("[mag]\nsoft_iron = [[1, 0, 0], [0, 1, 0]]\n", "must be a 3x3 matrix"),
    ("[mag]\nhard_iron_T = [1e-6, 0]\n", "mag.hard_iron_T = [1e-06, 0]: must have 3 values"),
    ('[mag]\nmount = "sideways"\n', 'mag.mount = "sideways": unknown mounting preset'),
    ("[mag]\nmount = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]\n", "must be a 3x3 proper rotation"),
    ("[aiding]\nspeed_std = -0.1\n", "aiding.speed_std = -0.1: must be positive"),
    ("[imu.gyro]\nK3 = 1e308\n", "imu.gyro.K3 = 1e+308: implausible, at most 100"),
    ("[mag]\nfield_norm_T = 48000.0\n", "mag.field_norm_T = 48000.0: implausible, at most 0.001 [T]"),
    ("[flight]\naoa_deg = -90\n", "flight.aoa_deg = -90: implausible, at most 45 [deg]"),
    ('[flight]\naoa_deg = "2.5"\n', 'flight.aoa_deg = "2.5": must be a number'),
    ("imu = 3\n", "imu = 3: must be a table"),
    ("[imu]\ngyro = 3\n", "imu.gyro = 3: must be a table"),
    # once failed (internal error): integers beyond a float, and beyond Python's 4,300-digit int()
    ("[imu.gyro]\nK3 = 1" + "0" * 400 + "\n", "imu.gyro.K3 = 100000000000... (401 digits): must be a finite number"),
    ("[imu.gyro]\nK3 = [1e-4, -1" + "0" * 400 + ", 1e-4]\n", "(401 digits), 0.0001]: must be a finite number"),
    ("[mag]\nsoft_iron = [[1" + "0" * 309 + ", 0, 0], [0, 1, 0], [0, 0, 1]]\n", "must be a finite number"),
    ("[imu.gyro]\nK3 = 1" + "0" * 5000 + "\n", "not a valid TOML profile (Exceeds the limit (4300 digits)"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_bad_values_are_refused_by_key_and_value(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        profile.load(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and message in msg and "\n" not in msg


def test_cli_message_is_one_line(tmp_path, run):
    path = _write(tmp_path, "[imu.gyro]\nK3 = -1.0\n")
    code, _, err = run("simulate", "static-bench", "-o", tmp_path / "o.mcap", "--duration", 1, "--profile", path)
    assert code == 2
    assert err == f"gins: error: {path}: imu.gyro.K3 = -1.0: must be positive\n"
    assert not (tmp_path / "o.mcap").exists()


def test_unknown_keys_warn_and_load(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="gins"):
        p = profile.load(_write(tmp_path, "[aiding]\nspeed_std = 0.02\nwobble = 3\n[extra]\na = 1\n"))
    assert p["aiding"]["wobble"] == 3
    text = " ".join(r.getMessage() for r in caplog.records)
    assert "aiding.wobble" in text and "[extra]" in text


def test_provenance_is_free(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="gins"):
        profile.load(_write(tmp_path, "[provenance.allan]\ninput = 'x'\nfit_cost = [1, 2]\n"))
    assert caplog.records == []


def test_save_refuses_an_invalid_profile(tmp_path):
    with pytest.raises(InputError, match="imu.gyro.T"):
        profile.save({"imu": {"gyro": {"T": [1.0, -2.0, 3.0]}}}, tmp_path / "p.toml")
    assert not (tmp_path / "p.toml").exists()


def test_axis_values():
    assert profile.axis_values({"K3": 2}, "K3") == [2.0, 2.0, 2.0]
    assert profile.axis_values({"K3": [1, 2, 3]}, "K3") == [1.0, 2.0, 3.0]
    assert profile.axis_values({}, "b", [0.0] * 3) == [0.0] * 3
    with pytest.raises(InputError, match="lacks"):
        profile.axis_values({}, "K3")


# --- fuzzing: random TOML documents over the schema's names and random ones
_names = st.sampled_from(sorted({*profile.SCHEMA, *(k for s in profile.SCHEMA.values() for k in s),
                                 "gyro", "accel", "provenance", "zz", "K3"}))
_scalars = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(2**63), 2**63 - 1),
                     st.integers(-(10**400), 10**400),   # TOML's integers are not bounded by tomllib
                     st.text(max_size=8), st.booleans())
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4), max_leaves=12)
_tables = st.recursive(st.dictionaries(_names, _values, max_size=5),
                       lambda inner: st.dictionaries(_names, st.one_of(_values, inner), max_size=4), max_leaves=20)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=_tables)
def test_fuzz_random_profiles_never_crash(tmp_path, doc):
    path = tmp_path / "f.toml"
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return  # not representable in TOML (e.g. mixed array types in old writers)
    path.write_text(text)
    try:
        p = profile.load(path)
    except InputError as exc:
        msg = str(exc)
        assert msg.startswith(f"{path}: ") and "\n" not in msg
        return
    assert isinstance(p, dict)
    # what loads is usable: every known per-axis constant gives 3 finite numbers
    for sec in ("imu.gyro", "imu.accel"):
        d = p
        for part in sec.split("."):
            d = d.get(part, {}) if isinstance(d, dict) else {}
        for k in ("T", "K1", "K2", "K3"):
            if isinstance(d, dict) and k in d:
                assert all(math.isfinite(x) for x in profile.axis_values(d, k))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=200))
def test_fuzz_garbage_bytes(tmp_path, data):
    path = tmp_path / "g.toml"
    path.write_bytes(data)
    try:
        profile.load(path)
    except InputError as exc:
        assert str(exc).startswith(f"{path}: ")


def test_a_written_profile_carries_its_units(tmp_path):
    """Every schema key a command writes has a comment line with its unit before it, and the
    file reads back to the same profile."""
    from gins import profile as gp

    prof = gp.load(ROOT / "calibration" / "estimated.toml")
    gp.save(prof, tmp_path / "p.toml")
    lines = (tmp_path / "p.toml").read_text().splitlines()
    keyed = [i for i, ln in enumerate(lines) if " = " in ln and ln.split(" = ")[0] in ("T", "K1", "K2", "K3")]
    assert keyed
    assert all(lines[i - 1].startswith(f"# {lines[i].split(' = ')[0]} [") for i in keyed)
    assert any(ln.startswith("# K3 [rad/s/sqrt(Hz)]:") for ln in lines)
    assert any(ln.startswith("# K3 [m/s^2/sqrt(Hz)]:") for ln in lines)
    assert gp.load(tmp_path / "p.toml") == prof
