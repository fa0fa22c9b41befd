"""The dead-reckoning navigator (no IMU): process model, current and surface drift recovered from a
synthetic glider with a known truth, real Seaglider dives against the basestation, missions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gins.io.streams import Log
from gins.nav.dead_reckoning import DrOptions, run_dr
from gins.nav.process import dr
from gins.nav.state import dr_layout
from gins.units import NS

R_EARTH = 6378137.0
T0 = 1_700_000_000 * NS
LAT0, LON0 = 40.0, 10.0


def _glider(seed=0, current=(0.10, 0.05), drift=(0.25, -0.10), heading_deg=60.0, speed=0.30, pitch_deg=20.0,
            depth_max=200.0, surface_s=600.0, fix_std=3.0, dt=4.0):
    """A sawtooth dive (down and up at +-pitch, glide path = pitch) between two surface periods.

    The truth is integrated here on its own (1 s Euler on a spherical Earth, a formulation apart from
    the filter's); the ahrs/depth/speed samples every ``dt`` s; fixes every 60 s at the surface."""
    rng = np.random.default_rng(seed)
    w = speed * np.sin(np.radians(pitch_deg))
    t_dive = 2 * depth_max / w
    T = surface_s + t_dive + surface_s
    t = np.arange(0.0, T + 1.0, 1.0)
    under = (t >= surface_s) & (t <= surface_s + t_dive)
    tau = t - surface_s
    depth = np.where(under, np.where(tau < t_dive / 2, w * tau, w * (t_dive - tau)), 0.0)
    pitch = np.where(under, np.where(tau < t_dive / 2, -pitch_deg, pitch_deg), 0.0)
    h = np.radians(heading_deg)
    vh = speed * np.cos(np.radians(pitch_deg))
    ve = np.where(under, vh * np.sin(h) + current[0], drift[0])
    vn = np.where(under, vh * np.cos(h) + current[1], drift[1])
    e = np.concatenate([[0.0], np.cumsum(ve[:-1])])
    n = np.concatenate([[0.0], np.cumsum(vn[:-1])])
    lat = LAT0 + np.degrees(n / R_EARTH)
    lon = LON0 + np.degrees(e / (R_EARTH * np.cos(np.radians(LAT0))))
    ts = np.arange(0.0, T, dt)
    k = np.searchsorted(t, ts)
    ns = (T0 + np.round(ts * NS)).astype(np.int64)
    lg = Log(source="synthetic")
    lg.add("ahrs", pd.DataFrame({"t": ns, "heading": heading_deg + rng.normal(0, 0.5, len(ts)),
                                 "pitch": pitch[k], "roll": np.zeros(len(ts))}))
    lg.add("depth", pd.DataFrame({"t": ns, "depth": depth[k] + rng.normal(0, 0.02, len(ts)),
                                  "pressure": 101325.0 + depth[k] * 1e4}))
    sp = np.where(under[k], speed + rng.normal(0, 0.005, len(ts)), np.nan)
    lg.add("speed", pd.DataFrame({"t": ns, "speed": sp, "glide_angle": pitch[k]}))
    tf = np.concatenate([np.arange(0.0, surface_s - 30, 60.0), np.arange(surface_s + t_dive + 60, T, 60.0)])
    kf = np.searchsorted(t, tf)
    fe = e[kf] + rng.normal(0, fix_std, len(tf))
    fn = n[kf] + rng.normal(0, fix_std, len(tf))
    lg.add("gps", pd.DataFrame({"t": (T0 + tf * NS).astype(np.int64), "lat": LAT0 + np.degrees(fn / R_EARTH),
                                "lon": LON0 + np.degrees(fe / (R_EARTH * np.cos(np.radians(LAT0)))),
                                "alt": 0.0, "fix": np.zeros(len(tf), np.int8), "h_std": fix_std, "v_std": np.nan}))
    truth = pd.DataFrame({"t": (T0 + t * NS).astype(np.int64), "lat": lat, "lon": lon, "depth": depth})
    return lg, truth


PROF = {"aiding": {"gps_std": 3.0, "heading_std_deg": 0.5, "speed_std": 0.005}}


def test_velocity_jacobian_against_finite_differences():
    """F = dv/dx of the process model against central differences through the nominal velocity."""
    lay = dr_layout(("SPEED_SCALE", "HEADING_BIAS", "SURFACE_DRIFT"))
    x = np.zeros(lay.n_nom)
    x[lay.n("POS")] = np.radians(LAT0), np.radians(LON0), -50.0
    x[lay.n("CURRENT")] = 0.1, -0.05
    x[lay.n("SPEED_SCALE")] = 0.03
    x[lay.n("HEADING_BIAS")] = np.radians(2.0)
    x[lay.n("SURFACE_DRIFT")] = 0.2, 0.1
    for surface in (0.0, 1.0):
        u = np.array([np.radians(130.0), 0.28, 0.0, 0.0, surface, -50.0])
        F = dr.system(x, lay.nom, lay.err, u, u, lay.n_err)

        def rate(xx, u=u, surface=surface):  # the ground velocity: the surface drift, else the flying one
            if surface:
                return xx[lay.n("SURFACE_DRIFT")].copy()
            return dr.velocity(xx, lay.nom, u)

        for b in ("CURRENT", "SPEED_SCALE", "HEADING_BIAS", "SURFACE_DRIFT"):
            for i, col in enumerate(range(lay.e(b).start, lay.e(b).stop)):
                xp, xm = x.copy(), x.copy()
                xp[lay.n(b).start + i] += 1e-6
                xm[lay.n(b).start + i] -= 1e-6
                num = (rate(xp) - rate(xm)) / 2e-6
                np.testing.assert_allclose(F[lay.e("POS").start:lay.e("POS").start + 2, col], num, atol=1e-8)


def _enu_error(nav, truth):
    tt = truth["t"].to_numpy()
    lat = np.interp(nav["t"].to_numpy(), tt, truth["lat"].to_numpy())
    lon = np.interp(nav["t"].to_numpy(), tt, truth["lon"].to_numpy())
    de = np.radians(nav["lon"].to_numpy() - lon) * R_EARTH * np.cos(np.radians(LAT0))
    dn = np.radians(nav["lat"].to_numpy() - lat) * R_EARTH
    return de, dn


def test_current_and_surface_drift_recovered():
    """A constant current under a different surface drift: the DAC within 3 mm/s (measured 0.6 east,
    1.4 north), inside its 3 sigma, the underwater track within its 3 sigma, the surface drift found."""
    lg, truth = _glider()
    res = run_dr(lg, PROF, DrOptions())
    d = res.dives.iloc[0]
    print(f"DAC {d.dac_e:.4f} +- {d.dac_e_std:.4f}, {d.dac_n:.4f} +- {d.dac_n_std:.4f}")
    assert abs(d.dac_e - 0.10) < 0.003 and abs(d.dac_n - 0.05) < 0.003
    assert abs(d.dac_e - 0.10) < 3 * d.dac_e_std and abs(d.dac_n - 0.05) < 3 * d.dac_n_std
    nav = res.nav
    de, dn = _enu_error(nav, truth)
    under = nav["underwater"].to_numpy()
    inside = (np.abs(de) < 3 * nav["lon_std"]) & (np.abs(dn) < 3 * nav["lat_std"])
    rms = np.sqrt(np.mean(de[under] ** 2 + dn[under] ** 2))
    print(f"underwater RMS {rms:.1f} m, inside 3 sigma {inside[under].mean():.3f}")
    assert inside[under].mean() > 0.95
    at_surface = ~under
    np.testing.assert_allclose(nav.loc[at_surface, "surface_drift_e"].median(), 0.25, atol=0.01)
    np.testing.assert_allclose(nav.loc[at_surface, "surface_drift_n"].median(), -0.10, atol=0.01)


def test_no_surface_drift_mode_is_the_basestation_convention():
    """--surface-drift none: one current from the last fix before the dive to the first after it,
    as (GPS displacement - DR displacement) / time, computed here independently."""
    lg, truth = _glider(seed=3, fix_std=0.3)  # fixes precise enough that their noise does not hide the comparison
    res = run_dr(lg, PROF, DrOptions(surface_drift="none", speed_scale=False, heading_bias=False))
    d = res.dives.iloc[0]
    g = lg["gps"]
    a = g[g["t"] <= d.t_start].iloc[-1]
    b = g[g["t"] >= d.t_end].iloc[0]
    T = (b["t"] - a["t"]) / NS
    ge = np.radians(b["lon"] - a["lon"]) * R_EARTH * np.cos(np.radians(LAT0))
    gn = np.radians(b["lat"] - a["lat"]) * R_EARTH
    sp, ah = lg["speed"], lg["ahrs"]
    ts = sp["t"].to_numpy() / NS
    hz = np.nan_to_num(sp["speed"].to_numpy() * np.cos(np.radians(sp["glide_angle"].to_numpy())))
    psi = np.radians(ah["heading"].to_numpy())
    sel = (sp["t"] >= a["t"]) & (sp["t"] <= b["t"])
    dre = np.trapezoid((hz * np.sin(psi))[sel], ts[sel])
    drn = np.trapezoid((hz * np.cos(psi))[sel], ts[sel])
    bs = np.array([(ge - dre) / T, (gn - drn) / T])
    print("ours", d.dac_e, d.dac_n, "basestation-style", bs)
    np.testing.assert_allclose([d.dac_e, d.dac_n], bs, atol=0.001)
    # the surface time inside the window is charged to the current: the DAC is pulled towards the
    # surface drift (0.25 east) by the surface share of the window
    surface_s = T - (d.t_up - d.t_down) / NS
    assert abs(d.dac_e - (0.10 + (0.25 - 0.10) * surface_s / T)) < 0.001


def test_no_fix_after_the_dive_keeps_the_current_prior():
    """Without a fix after the dive nothing observes the current: it keeps its prior std."""
    lg, _ = _glider(seed=1)
    g = lg["gps"]
    lg.streams["gps"] = g[g["t"] < T0 + 600 * NS].reset_index(drop=True)
    res = run_dr(lg, PROF, DrOptions())
    std = res.nav["current_e_std"].to_numpy()
    assert std.min() > 0.29  # prior 0.3 m/s (+ its random walk)


def test_heading_bias_widens_the_dac_std_not_the_estimate():
    lg, _ = _glider(seed=2)
    a = run_dr(lg, PROF, DrOptions(heading_bias=False, speed_scale=False)).dives.iloc[0]
    b = run_dr(lg, PROF, DrOptions()).dives.iloc[0]
    assert b.dac_e_std > 2 * a.dac_e_std
    assert abs(b.dac_e - a.dac_e) < 0.002


def test_errors_name_the_problem():
    from gins.errors import InputError

    lg, _ = _glider()
    del lg.streams["gps"]
    with pytest.raises(InputError, match="no GPS fix"):
        run_dr(lg, PROF)
    lg, _ = _glider()
    del lg.streams["depth"]
    with pytest.raises(InputError, match="depth"):
        run_dr(lg, PROF)
    lg, _ = _glider()
    with pytest.raises(InputError, match="surface-drift"):
        run_dr(lg, PROF, DrOptions(surface_drift="sometimes"))


# --- real Seaglider dives --------------------------------------------------------------------------

def _sg(realdata):
    d = realdata / "seaglider-sg167"
    if not d.is_dir():
        pytest.skip("../shared/realdata/seaglider-sg167 absent")
    return d


@pytest.mark.parametrize("source,suffix", [("hdm", ""), ("gsm", "_gsm")])
def test_sg167_dac_matches_the_basestation(realdata, source, suffix):
    """SG167 dives 93-97, --surface-drift none: our DAC within 1 cm/s of the basestation's for its
    own speed (measured: within 0.37 cm/s), and the smoothed track within its 2 sigma of every fix."""
    from scipy.io import netcdf_file

    from gins.io.importers.seaglider import read_dive

    d = _sg(realdata)
    for n in range(93, 98):
        f = d / f"p16700{n}.nc"
        lg = read_dive(f, speed_source=source)
        res = run_dr(lg, {}, DrOptions(surface_drift="none"))
        v = netcdf_file(f, "r", mmap=False).variables
        be, bn = float(v[f"depth_avg_curr_east{suffix}"].data), float(v[f"depth_avg_curr_north{suffix}"].data)
        dv = res.dives.iloc[0]
        print(n, source, f"{dv.dac_e:+.4f} {dv.dac_n:+.4f} vs {be:+.4f} {bn:+.4f}")
        assert abs(dv.dac_e - be) < 0.0075 and abs(dv.dac_n - bn) < 0.0075
        nav = res.nav
        for _, fx in res.fixes.iterrows():
            i = int(np.argmin(np.abs(nav["t"].to_numpy() - fx["t"])))
            de = np.radians(nav["lon"].iloc[i] - fx["lon"]) * R_EARTH * np.cos(np.radians(fx["lat"]))
            dn = np.radians(nav["lat"].iloc[i] - fx["lat"]) * R_EARTH
            assert abs(de) <= 2 * nav["lon_std"].iloc[i] and abs(dn) <= 2 * nav["lat_std"].iloc[i]


def test_mission_with_a_corrupt_dive(realdata, run, tmp_path):
    """gins pipeline on a folder: the good dives finish, the bad one is named, a second run skips
    what is done."""
    d = _sg(realdata)
    src = tmp_path / "mission"
    src.mkdir()
    for n in (96, 97):
        (src / f"p16700{n}.nc").symlink_to(d / f"p16700{n}.nc")
    (src / "p1670098.nc").write_bytes(b"CDF\x01" + bytes(200))
    code, out, err = run("pipeline", src, "-o", tmp_path / "out", "-j", "2", "--surface-drift", "none")
    assert code == 1, err
    assert "p1670098" in err and "2 dive(s) processed" in out
    dv = pd.read_parquet(tmp_path / "out" / "nav" / "dr" / "dives.parquet")
    assert sorted(dv["dive"].astype(int)) == [96, 97]
    m = json.loads((tmp_path / "out" / "report" / "metrics.json").read_text())
    assert m["fixes"]["within_2sigma"] == m["fixes"]["n"]
    code, out, err = run("pipeline", src, "-o", tmp_path / "out", "-j", "1", "--surface-drift", "none")
    assert "0 dive(s) processed, 2 already done" in out
    # the mission as an OceanGliders file
    pytest.importorskip("xarray")
    from tests.io.test_og1 import META

    (tmp_path / "meta.toml").write_text(META)
    code, out, err = run("export", "og1", tmp_path / "out", "-o", tmp_path / "m.nc", "--meta", tmp_path / "meta.toml")
    assert code == 0, err
    import xarray as xr

    with xr.open_dataset(tmp_path / "m.nc") as ds:
        wcur = ds["WCUR_X"].to_numpy()
        assert sorted(np.unique(ds["DIVE_NUMBER"].to_numpy()[np.isfinite(wcur)]).astype(int)) == [96, 97]
        np.testing.assert_allclose(np.unique(wcur[np.isfinite(wcur)]), np.sort(dv["dac_e"].to_numpy()), rtol=1e-6)


def test_process_chooses_dr_for_a_log_without_imu(realdata, run, tmp_path):
    d = _sg(realdata)
    code, _, err = run("import", "seaglider", d / "p1670096.nc", "-o", tmp_path / "sg96")
    assert code == 0, err
    code, out, err = run("process", tmp_path / "sg96", "-p", Path("calibration/default-mems.toml"), "-o",
                         tmp_path / "nav")
    assert code == 0, err
    assert "dead-reckoning filter (dr)" in err
    nav = pd.read_parquet(tmp_path / "nav" / "nav.parquet")
    assert {"lat", "lon", "depth", "alt", "heading", "pitch", "roll", "heading_std", "pitch_std", "roll_std", "speed",
            "speed_std", "current_e", "current_e_std", "current_n", "current_n_std", "lat_std", "lon_std", "alt_std",
            "dive"} <= set(nav.columns)
    assert (tmp_path / "nav" / "dives.parquet").is_file() and (tmp_path / "nav" / "forward.parquet").is_file()


def test_a_dr_profile_needs_no_imu_sections(realdata, run, tmp_path):
    d = _sg(realdata)
    prof = tmp_path / "aoa.toml"
    prof.write_text("[flight]\naoa_deg = 2.5\n")
    code, out, err = run("process", d / "p1670096.nc", "-p", prof, "-o", tmp_path / "nav")
    assert code == 0, err
    assert "dive 1: DAC east" in out


def test_simulated_glider_without_imu_end_to_end(run, tmp_path):
    """gins simulate glider-noimu (attitude every 4 s, depth, fixes at the surface, no speed: our
    flight model with the profile's angle of attack) through gins pipeline: each dive's DAC within
    2 mm/s of the simulated current (measured within 0.5 mm/s), the underwater track within 9 m RMS
    of the truth (measured 4.3 m) and mostly inside its 3 sigma (measured 90%)."""
    log = tmp_path / "noimu.mcap"
    code, _, err = run("simulate", "glider-noimu", "-o", log, "--seed", "3", "--current", "0.10,0.05", "--aoa", "2.5")
    assert code == 0, err
    prof = tmp_path / "aoa.toml"
    prof.write_text("[flight]\naoa_deg = 2.5\n")
    code, out, err = run("pipeline", log, "-o", tmp_path / "out", "-p", prof)
    assert code == 0, err
    m = json.loads((tmp_path / "out" / "report" / "metrics.json").read_text())["filters"]["dr"]
    for d in m["dives"]:
        assert abs(d["dac_e"] - 0.10) < 0.002 and abs(d["dac_n"] - 0.05) < 0.002, d
    uw = m["vs_truth"]["underwater"]
    print(f"underwater {uw['horizontal']['rmse']:.2f} m RMS, inside 3 sigma {uw['inside_3sigma']:.3f}")
    assert uw["horizontal"]["rmse"] < 9.0 and uw["inside_3sigma"] > 0.8


@pytest.mark.parametrize("mode", ["model", "none"])
def test_slocum_segments_match_the_gliders_water_velocity(realdata, run, tmp_path, mode):
    """Slocum amadeus and sebastian 2014-204-05-000: our DAC within 3 cm/s of the glider's own water
    velocity for the segment (measured: within 2.0 cm/s, both surface-drift modes)."""
    d = realdata / "slocum-dbdreader"
    if not d.is_dir():
        pytest.skip("../shared/realdata/slocum-dbdreader absent")
    pytest.importorskip("dbdreader")
    files = [d / f"{n}-2014-204-05-000.dbd" for n in ("amadeus", "sebastian")]
    code, out, err = run("pipeline", *files, "-o", tmp_path / "out", "-j", "1", "--surface-drift", mode)
    assert code == 0, err
    dv = pd.read_parquet(tmp_path / "out" / "nav" / "dr" / "dives.parquet")
    assert len(dv) == 2
    for _, r in dv.iterrows():
        print(r["unit"], f"{r.dac_e:+.4f} {r.dac_n:+.4f} vs {r.vehicle_dac_e:+.4f} {r.vehicle_dac_n:+.4f}")
        assert abs(r.dac_e - r.vehicle_dac_e) < 0.03 and abs(r.dac_n - r.vehicle_dac_n) < 0.03


def test_no_fix_before_the_dive_is_not_a_confident_current():
    """Only fixes after the dive: the position before them is unknown, and so is the current: the
    DAC keeps its prior std instead of a confident number made from a wrong start."""
    lg, _ = _glider(seed=4)
    g = lg["gps"]
    lg.streams["gps"] = g[g["t"] > T0 + 1000 * NS].reset_index(drop=True)
    res = run_dr(lg, PROF, DrOptions(surface_drift="none"))
    d = res.dives.iloc[0]
    assert d.dac_e_std > 0.25 and d.dac_n_std > 0.25


def test_one_log_of_several_dives_without_surface_drift(realdata):
    """SG167 dives 93-97 as one log, --surface-drift none: each dive's current from its own last fix
    before to first fix after (the surface time between dives is not charged to it); with the speed
    scale and heading bias held (as the basestation does), within 0.75 cm/s of the basestation
    (measured: within 0.4 cm/s)."""
    from scipy.io import netcdf_file

    from gins.io.importers.seaglider import read_dives

    d = _sg(realdata)
    files = [d / f"p16700{n}.nc" for n in range(93, 98)]
    res = run_dr(read_dives(files), {}, DrOptions(surface_drift="none", speed_scale=False, heading_bias=False))
    assert len(res.dives) == 5 and res.counts["gps"]["rejected"] == 0
    for f, (_, dv) in zip(files, res.dives.iterrows(), strict=True):
        v = netcdf_file(f, "r", mmap=False).variables
        be, bn = float(v["depth_avg_curr_east"].data), float(v["depth_avg_curr_north"].data)
        print(f.stem, f"{dv.dac_e:+.4f} {dv.dac_n:+.4f} vs {be:+.4f} {bn:+.4f}")
        assert abs(dv.dac_e - be) < 0.0075 and abs(dv.dac_n - bn) < 0.0075


def test_mission_redone_when_its_settings_change(realdata, run, tmp_path):
    d = _sg(realdata)
    args = ("pipeline", d / "p1670096.nc", "-o", tmp_path / "out", "-j", "1")
    code, out, err = run(*args, "--surface-drift", "none")
    assert code == 0, err
    code, out, err = run(*args, "--surface-drift", "none")
    assert "0 dive(s) processed, 1 already done" in out
    code, out, err = run(*args, "--speed-source", "gsm")
    assert "1 dive(s) processed, 0 already done" in out


def test_a_seaglider_dive_without_magnetometer_uses_the_compass(realdata, tmp_path):
    """A dive file without eng_mag_x/y/z is imported and dead-reckoned on the vehicle's compass."""
    from scipy.io import netcdf_file

    from gins.io.importers.seaglider import read_dive

    src = _sg(realdata) / "p1670096.nc"
    dst = tmp_path / "p1670096.nc"
    with netcdf_file(src, "r", mmap=False) as a, netcdf_file(dst, "w") as b:
        for name, size in a.dimensions.items():
            b.createDimension(name, size)
        for k, v in a.variables.items():
            if not k.startswith("eng_mag"):
                w = b.createVariable(k, v.data.dtype, v.dimensions)
                w[...] = v.data
    lg = read_dive(dst)
    assert "mag" not in lg and "ahrs" in lg
    res = run_dr(lg, {}, DrOptions(surface_drift="none"))
    assert res.meta["heading_source"] == "compass"
    assert abs(res.dives.iloc[0].dac_e - 0.0940) < 0.0075  # the basestation's, on its own compass


def test_heading_bias_prior_takes_what_no_calibration_sees():
    """The compass's prior: 1 deg, with the field model's declination error and the mount's yaw in
    quadrature (hand-computed), the whole of it when given."""
    from gins.nav.dead_reckoning import heading_bias_std_deg

    assert heading_bias_std_deg({}) == 1.0
    prof = {"aiding": {"declination_std_deg": 0.3}, "mag": {"mount_yaw_std_deg": 0.4}}
    assert heading_bias_std_deg(prof) == pytest.approx(np.sqrt(1.0 + 0.09 + 0.16), rel=1e-12)
    prof["aiding"]["heading_bias_std_deg"] = 2.0
    assert heading_bias_std_deg(prof) == 2.0
