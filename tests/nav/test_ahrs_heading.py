"""The AHRS-heading measurement: its innovation on known attitudes (wrapped), what it prepares from a log
(true heading, thinned to 1 Hz, none beside a magnetometer), and its H in the closed and open loop.
(H against finite differences is in test_measurements.py, with every registered model.)"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from gins import frames, profile
from gins.errors import InputError
from gins.io import Log, read_log
from gins.io.spill import Scratch
from gins.nav import heading_aiding, inputs
from gins.nav.filters import Options, run, run_filter
from gins.nav.measurements import BY_NAME, innovation, innovation_of_estimate
from gins.nav.measurements.ahrs_heading import AHRS_HEADING_STD_DEG, thin, thin_rows
from gins.nav.measurements.base import MP_SIZE
from gins.nav.output import MemorySink
from gins.nav.state import ins_layout
from gins.units import DEG, NS

ROOT = Path(__file__).resolve().parents[2]
LAY = ins_layout(15, ())
MODEL = BY_NAME["ahrs_heading"]
T0 = 1_700_000_000 * NS


def _y(heading_ins: float, heading_ref: float, pitch: float = 0.0, roll: float = 0.0) -> float:
    x = np.zeros(LAY.n_nom)
    x[LAY.n("ATT")] = frames.euler_to_quat(np.radians(heading_ins), np.radians(pitch), np.radians(roll))
    z = np.array([np.radians(heading_ref), 0, 0, 0])
    y, H, dim, _ = innovation(MODEL.code, x, np.zeros(LAY.n_err), LAY.nom, LAY.err, LAY.n_err, z, np.eye(3),
                              np.zeros(MP_SIZE))
    assert dim == 1 and H[0, LAY.e("ATT")].any() and not np.delete(H[0], LAY.e("ATT")).any()
    return float(np.degrees(y[0]))


def test_innovation_known_values():
    assert _y(40, 37) == pytest.approx(3.0)
    assert _y(1, 359) == pytest.approx(2.0)        # across north: wrapped
    assert _y(359, 1) == pytest.approx(-2.0)
    assert _y(200, 10, pitch=25, roll=-10) == pytest.approx(-170.0)


def test_open_loop_wrap_after_the_error_estimate():
    """kf-rk4: the free INS at 10 deg, an error estimate of (2 pi - 0.1) rad, the AHRS at 340 deg."""
    n = LAY.n_err
    x = np.zeros(LAY.n_nom)
    x[LAY.n("ATT")] = frames.euler_to_quat(np.radians(10), 0.0, 0.0)
    z = np.array([np.radians(340), 0, 0, 0])
    mp = np.zeros(MP_SIZE)
    _, H, _, _ = innovation(MODEL.code, x, np.zeros(n), LAY.nom, LAY.err, n, z, np.eye(3), mp)
    h = H[0, LAY.e("ATT")]
    dx = np.zeros(n)
    dx[LAY.e("ATT")] = h / (h @ h) * (2 * np.pi - 0.1)
    y = innovation_of_estimate(MODEL.code, x, dx, LAY.nom, LAY.err, n, z, np.eye(3), mp)[0]
    assert y[0] == pytest.approx(np.radians(30) - (2 * np.pi - 0.1) + 2 * np.pi, abs=1e-9)


def _aiding(lg: Log, std=None, aid=None, decl_deg: float = -14.0):
    return SimpleNamespace(log=lg, declination=decl_deg * DEG, opts=SimpleNamespace(heading_std_deg=std),
                           aid=aid or {})


def _log(reference: str, with_mag: bool = False) -> Log:
    lg = Log()
    t = T0 + np.round(np.arange(90) * NS / 30).astype(np.int64)  # 30 Hz for 3 s
    lg.add("ahrs", pd.DataFrame({"t": t, "heading": np.linspace(350, 370, 90) % 360, "pitch": 0.0, "roll": 0.0}),
           heading_reference=reference)
    if with_mag:
        lg.add("mag", pd.DataFrame({"t": t, "mag_x": 2e-5, "mag_y": 0.0, "mag_z": -4e-5}))
    return lg


def test_prepare_true_heading_thinned_to_one_hertz():
    ms = MODEL.prepare(_aiding(_log("magnetic")))
    assert list((ms.t - T0) / NS) == pytest.approx([0.0, 1.0, 2.0], abs=1e-9)
    head = np.linspace(350, 370, 90) % 360
    np.testing.assert_allclose(np.degrees(ms.z[:, 0]), head[[0, 30, 60]] - 14.0)  # magnetic + declination
    assert ms.R[0, 0, 0] == pytest.approx((AHRS_HEADING_STD_DEG * DEG) ** 2)
    ms = MODEL.prepare(_aiding(_log("true"), std=5.0))
    np.testing.assert_allclose(np.degrees(ms.z[:, 0]), head[[0, 30, 60]])             # already true
    assert ms.R[0, 0, 0] == pytest.approx((5.0 * DEG) ** 2)
    ms = MODEL.prepare(_aiding(_log("true"), aid={"ahrs_heading_std_deg": 3.0}))
    assert ms.R[0, 0, 0] == pytest.approx((3.0 * DEG) ** 2)


def test_none_without_an_ahrs_heading():
    assert MODEL.prepare(_aiding(Log())) is None
    lg = _log("true")
    lg.streams["ahrs"]["heading"] = np.nan
    assert MODEL.prepare(_aiding(lg)) is None


@pytest.mark.parametrize("with_mag, with_ahrs, choice, used", [
    (True, True, "auto", "mag"), (False, True, "auto", "ahrs"), (False, False, "auto", "none"),
    (True, True, "ahrs", "ahrs"), (True, True, "none", "none"), (True, False, "mag", "mag")])
def test_heading_aiding_choice(with_mag, with_ahrs, choice, used):
    lg = _log("magnetic", with_mag=with_mag) if with_ahrs else Log()
    if with_mag and not with_ahrs:
        lg.add("mag", pd.DataFrame({"t": [T0], "mag_x": [2e-5], "mag_y": [0.0], "mag_z": [-4e-5]}))
    assert heading_aiding.choose(lg, choice)[0] == used
    opts, rec = heading_aiding.with_heading_aiding(Options(heading_aiding=choice), lg, {})
    model = heading_aiding.MODEL[used]
    assert [u for u in opts.use if u in ("heading", "ahrs_heading")] == ([model] if model else [])
    assert rec["used"] == used and rec["requested"] == choice


def test_heading_aiding_refuses_a_missing_sensor():
    with pytest.raises(InputError, match="no magnetometer.*--heading-aiding ahrs"):
        heading_aiding.choose(_log("true"), "mag")
    with pytest.raises(InputError, match="no ahrs stream with a heading"):
        heading_aiding.choose(Log(), "ahrs")


def test_thin_rows_in_batches_is_thin_of_the_whole():
    rng = np.random.default_rng(3)
    t = T0 + np.cumsum(rng.integers(1, NS // 7, 400))
    df = pd.DataFrame({"t": t, "heading": rng.uniform(0, 360, 400)})
    df.loc[rng.choice(400, 40, replace=False), "heading"] = np.nan
    whole, _ = thin_rows(df)
    ok = df[np.isfinite(df["heading"])]
    assert list(whole["t"]) == list(ok["t"].to_numpy()[thin(ok["t"].to_numpy())])
    for cuts in ([37], [5, 6, 200], list(range(0, 400, 9))):
        parts, last = [], None
        for a, b in zip([0, *cuts], [*cuts, 400], strict=True):
            kept, last = thin_rows(df.iloc[a:b], last)
            parts.append(kept)
        assert list(pd.concat(parts)["t"]) == list(whole["t"])


def _trolley(tmp_path) -> Log:
    lg = read_log(str(ROOT / "sample_logs" / "trolley-rect.mcap"))
    out = Log(meta=lg.meta, stream_meta=lg.stream_meta, source="trolley without mag")
    for name in ("imu", "ahrs", "gps", "speed"):
        if name in lg.streams:
            out.add(name, lg[name], **lg.stream_meta.get(name, {}))
    return out


def test_a_log_without_magnetometer_is_aided_by_its_ahrs(tmp_path):
    """The bundled trolley without its magnetometer: auto takes the ahrs heading, 1 Hz, every window
    (before the filter's input held the ahrs stream, none of its updates reached the filter), the
    initial heading from it; a run in small windows gives the same solution to the bit."""
    lg = _trolley(tmp_path)
    prof = profile.load(ROOT / "calibration" / "estimated.toml")
    res = run_filter(lg, prof, "ekf-rk4", Options())
    c = res.counts["ahrs_heading"]
    assert c["total"] == 331 and c["used"] >= 0.9 * c["total"]
    assert res.counts["heading"]["total"] == 0
    assert res.meta["heading_aiding"]["used"] == "ahrs" and res.meta["initial"]["heading_from"] == "ahrs"
    a0 = lg["ahrs"]["heading"].iloc[0]
    assert frames.wrap_180(res.meta["initial"]["heading_deg"] - a0) == pytest.approx(0.0, abs=1.0)
    sink = MemorySink()
    with Scratch() as scratch:
        run(inputs.from_log(lg), prof, "ekf-rk4", Options(), sink, scratch, window=16, max_epochs=8)
    pd.testing.assert_frame_equal(sink.frames["nav"], res.nav)
    none = run_filter(lg, prof, "ekf-rk4", Options(heading_aiding="none"))
    assert none.counts["ahrs_heading"]["total"] == 0 and none.meta["heading_aiding"]["used"] == "none"


def test_thin():
    t = np.array([0, 10, 999, 1000, 1500, 2001, 2002]) * 1_000_000
    assert list(thin(t)) == [0, 3, 5]
    assert list(thin(np.array([], dtype=np.int64))) == []


def test_cli_heading_aiding_of_a_missing_sensor_is_one_line(tmp_path, run):
    from gins.io import write_log

    log_path = tmp_path / "nomag.mcap"
    write_log(_trolley(tmp_path), log_path)
    code, _, err = run("process", log_path, "-p", ROOT / "calibration" / "estimated.toml", "-o", tmp_path / "nav",
                       "--heading-aiding", "mag")
    assert code == 2
    assert err.strip().splitlines()[-1].startswith("gins: error: ") and "Traceback" not in err
    assert "--heading-aiding mag: the log has no magnetometer" in err and "--heading-aiding ahrs" in err
    assert not (tmp_path / "nav").exists()


def test_every_input_holds_the_same_thinned_ahrs(tmp_path):
    """The filter's input read whole, from a Parquet folder and from an MCAP file (a batch or a chunk at
    a time) holds the same ahrs rows: the first finite heading of each second."""
    from gins.io import write_log

    lg = _trolley(tmp_path)
    write_log(lg, tmp_path / "pq")
    write_log(lg, tmp_path / "log.mcap")
    want = lg["ahrs"]["t"].to_numpy()[thin(lg["ahrs"]["t"].to_numpy())]
    with Scratch() as s1, Scratch() as s2:
        views = [inputs.from_log(lg).view, inputs.from_parquet(tmp_path / "pq", s1).view,
                 inputs.from_mcap(tmp_path / "log.mcap", s2).view]
        for v in views:
            assert list(v["ahrs"].columns) == ["t", "heading"]
            np.testing.assert_array_equal(v["ahrs"]["t"].to_numpy(), want)
            np.testing.assert_allclose(v["ahrs"]["heading"].to_numpy(), views[0]["ahrs"]["heading"].to_numpy())


def test_report_compares_a_magnetic_ahrs_like_for_like():
    """gins report: a solution (true heading, declination -14 deg) against a magnetic ahrs reference
    gets the declination added to the reference, not 14 deg of error."""
    from gins.report.metrics import metrics

    t = T0 + np.arange(50) * NS
    true = np.linspace(350, 380, 50) % 360
    ref = Log()
    ref.add("ahrs", pd.DataFrame({"t": t, "heading": (true + 14.0) % 360, "pitch": 0.0, "roll": 0.0}),
            heading_reference="magnetic")
    nav = pd.DataFrame({"t": t, "lat": 0.5, "lon": 0.1, "alt": 0.0, "heading": true, "pitch": 0.0, "roll": 0.0})
    nav.attrs["gins"] = {"meta": {"declination_deg": -14.0}}
    m = metrics({"ekf-rk4": nav}, ref)[0]["filters"]["ekf-rk4"]
    assert m["vs_ahrs"]["heading"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert m["ahrs_declination_added_deg"] == -14.0
    ref.stream_meta["ahrs"]["heading_reference"] = "true"
    m = metrics({"ekf-rk4": nav}, ref)[0]["filters"]["ekf-rk4"]
    assert m["vs_ahrs"]["heading"]["rmse"] == pytest.approx(14.0, abs=1e-6)
