"""``gins export og1``: an OceanGliders 1.0 trajectory from a synthetic solution folder that
follows the dead-reckoning contract (OUT/nav/<filter>/{nav,dives,fixes}.parquet).

The expectations come from the OG1 terms of reference (OG_Format.adoc: mandatory variables and
global attributes, file and id naming, date format) and from independent computations (the
degree lengths of the WGS-84 ellipsoid by their cosine series, phases by hand); the OceanGliders
compliance checker (cc-plugin-og) and the CF-1.10 checker run on the output where installed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gins.io.parquet import write_stream

xr = pytest.importorskip("xarray")
pytest.importorskip("netCDF4")

NS = 10**9
T_DEPLOY = 1_565_604_180 * NS          # 2019-08-12T10:03:00Z
DIVES = (93, 94, 95)

META = textwrap.dedent('''\
    [platform]
    serial_number = "sg167"
    model = "Kongsberg Maritime Seaglider M1 glider"
    wmo_identifier = ""
    depth_rating = 1000

    [deployment]
    time = 2019-08-12T12:03:00+02:00
    latitude = 47.7
    longitude = -125.4
    data_mode = "D"

    [[contributors]]
    name = "Jane Doe"
    email = "jane.doe@example.org"
    role = "PI"
    role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0004/"

    [[contributors]]
    name = "Sam Pilot"
    role = "glider pilot"
    role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0005/"

    [[institutions]]
    name = "Example Oceanographic Institute"
    role = "Operator"
    role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0003/"

    [attributes]
    project = "gins tests"
    ''')

# OG_Format.adoc, "Global attributes": the mandatory ones
MANDATORY_GLOBALS = ("title", "platform", "platform_vocabulary", "id", "contributor_name", "contributor_email",
                     "contributor_role", "contributor_role_vocabulary", "contributing_institutions",
                     "contributing_institutions_role", "contributing_institutions_role_vocabulary", "rtqc_method",
                     "start_date", "date_created", "featureType", "Conventions")
# OG_Format.adoc: coordinates, GPS, trajectory, platform, deployment variables marked mandatory
MANDATORY_VARS = ("TIME", "LATITUDE", "LONGITUDE", "DEPTH", "TIME_GPS", "LATITUDE_GPS", "LONGITUDE_GPS",
                  "TRAJECTORY", "WMO_IDENTIFIER", "PLATFORM_MODEL", "PLATFORM_SERIAL_NUMBER", "DEPLOYMENT_TIME",
                  "DEPLOYMENT_LATITUDE", "DEPLOYMENT_LONGITUDE")


def mission(seed: int = 0):
    """(nav, dives, fixes) of three dives: fixes at the surface, a V-shaped dive to 200-400 m,
    30 s epochs; the second fix after dive 95 was rejected by the filter."""
    rng = np.random.default_rng(seed)
    nav, dives, fixes = [], [], []
    t, lat, lon = T_DEPLOY + 600 * NS, 47.70, -125.40
    for k, dive in enumerate(DIVES):
        for j in range(2):       # two fixes before the dive, 5 min apart
            fixes.append(dict(t=t + j * 300 * NS, lat=lat + 1e-4 * j, lon=lon - 1e-4 * j, h_std=4.0 + j, dive=dive,
                              used=True))
        t_start = t + 300 * NS
        t_down, t_up = t_start + 120 * NS, t_start + 120 * NS + 2 * 3600 * NS
        t_end = t_up + 240 * NS
        tt = np.arange(t_start, t_end, 30 * NS)
        bottom = 200.0 + 100 * k
        depth = np.interp(tt, [t_start, t_down, (t_down + t_up) // 2, t_up, t_end], [0.3, 2.5, bottom, 2.5, 0.2])
        n = len(tt)
        nav.append(pd.DataFrame({
            "t": tt.astype(np.int64), "dive": np.full(n, dive), "lat": lat + 2e-5 * np.arange(n),
            "lon": lon - 3e-5 * np.arange(n), "depth": depth, "alt": -depth,
            "heading": rng.uniform(-10, 370, n), "pitch": np.where(tt < (t_down + t_up) // 2, -18.0, 19.0),
            "roll": rng.normal(0, 3, n), "heading_std": np.full(n, 2.0), "speed": np.full(n, 0.25),
            "lat_std": 5 + 0.05 * np.arange(n), "lon_std": 6 + 0.04 * np.arange(n),
            "underwater": (tt >= t_down) & (tt <= t_up)}))
        dives.append(dict(dive=dive, t_start=int(t_start), t_end=int(t_end), t_down=int(t_down), t_up=int(t_up),
                          dac_e=0.03 + 0.02 * k, dac_n=-0.05 + 0.01 * k, dac_e_std=0.004 + 0.001 * k,
                          dac_n_std=0.005, max_depth=bottom, distance_through_water_m=1800.0, closure_e_m=1.0,
                          closure_n_m=-2.0, vehicle_dac_e=np.nan, vehicle_dac_n=np.nan))
        t = int(t_end)
        lat, lon = float(nav[-1]["lat"].iloc[-1]), float(nav[-1]["lon"].iloc[-1])
    fixes.append(dict(t=t, lat=lat, lon=lon, h_std=3.0, dive=DIVES[-1], used=True))
    fixes.append(dict(t=t + 200 * NS, lat=lat + 0.01, lon=lon, h_std=np.nan, dive=DIVES[-1], used=False))
    return pd.concat(nav, ignore_index=True), pd.DataFrame(dives), pd.DataFrame(fixes)


def write_solution(folder: Path, nav, dives, fixes, info: dict | None = None) -> Path:
    """A solution folder as the navigator writes it (gins stream files; dives without a t column)."""
    folder.mkdir(parents=True, exist_ok=True)
    write_stream(folder / "nav.parquet", "nav", nav, {"frame_id": "map"},
                 {"nav": json.dumps(info or {"filter": "dr", "heading_source": "vehicle compass"})})
    write_stream(folder / "fixes.parquet", "fixes", fixes)
    pq.write_table(pa.Table.from_pandas(dives, preserve_index=False), folder / "dives.parquet")
    return folder


@pytest.fixture
def out(tmp_path):
    write_solution(tmp_path / "OUT" / "nav" / "dr", *mission())
    (tmp_path / "meta.toml").write_text(META)
    return tmp_path


@pytest.fixture
def exported(out, run):
    code, stdout, err = run("export", "og1", out / "OUT", "-o", out / "m.nc", "--meta", out / "meta.toml")
    assert code == 0, err
    return out / "m.nc"


def open_og1(path):
    return xr.open_dataset(path, engine="netcdf4").load()


# ---------------------------------------------------------------- the format

def test_mandatory_variables_and_attributes(exported):
    with open_og1(exported) as ds:
        assert [v for v in MANDATORY_VARS if v not in ds.variables] == []
        assert [a for a in MANDATORY_GLOBALS if a not in ds.attrs] == []
        assert [a for a in MANDATORY_GLOBALS if ds.attrs[a] in ("", None)] == []
        assert list(ds.dims) == ["N_MEASUREMENTS"]
        assert ds.attrs["featureType"] == "trajectory"
        assert "CF-1.10" in ds.attrs["Conventions"] and "OG-1.0" in ds.attrs["Conventions"]
        for v in ("HEADING", "PITCH", "ROLL", "POSITION_STD_NORTH", "POSITION_STD_EAST", "POSITIONING_METHOD",
                  "WCUR_X", "WCUR_Y", "WCUR_X_STD", "WCUR_Y_STD", "PHASE", "DIVE_NUMBER"):
            assert ds[v].dims == ("N_MEASUREMENTS",), v
        # OG1: variable names in capitals, attribute names in lower case
        assert [v for v in ds.variables if v != v.upper()] == []
        assert [a for a in ds.attrs if a not in ("Conventions", "featureType") and a != a.lower()] == []


def test_ids_dates_and_people(exported):
    with open_og1(exported) as ds:
        # deployment 12:03 at UTC+2 is 10:03 UTC; id = <platform_serial>_<start_date>_<data_mode>
        assert ds.attrs["start_date"] == "20190812T100300"
        assert ds.attrs["id"] == "sg167_20190812T100300_D"
        assert str(ds["TRAJECTORY"].values) == "sg167_20190812T100300"
        assert ds["TRAJECTORY"].attrs["cf_role"] == "trajectory_id"
        for a in ("start_date", "date_created", "time_coverage_start", "time_coverage_end"):
            assert re.fullmatch(r"\d{8}T\d{6}", ds.attrs[a]), a
        assert ds.attrs["time_coverage_start"] == "20190812T101300"     # the first fix, 10 min after deployment
        assert str(ds["PLATFORM_SERIAL_NUMBER"].values) == "sg167"
        assert str(ds["WMO_IDENTIFIER"].values) == ""
        assert int(ds["PLATFORM_DEPTH_RATING"].values) == 1000
        assert ds["DEPLOYMENT_TIME"].values == np.datetime64("2019-08-12T10:03:00", "ns")
        assert float(ds["DEPLOYMENT_LATITUDE"]) == 47.7 and float(ds["DEPLOYMENT_LONGITUDE"]) == -125.4
        # comma-separated, one entry per contributor, in order, the non-PI's email left empty
        assert ds.attrs["contributor_name"] == "Jane Doe, Sam Pilot"
        assert ds.attrs["contributor_email"] == "jane.doe@example.org, "
        assert ds.attrs["contributor_role"] == "PI, glider pilot"
        assert ds.attrs["contributing_institutions_role"] == "Operator"
        assert ds.attrs["project"] == "gins tests"
        assert json.loads(ds.attrs["gins_navigation"])["heading_source"] == "vehicle compass"


def test_rows_are_the_epochs_and_the_fixes_in_time_order(exported):
    nav, dives, fixes = mission()
    with open_og1(exported) as ds:
        t = ds["TIME"].values.astype("datetime64[ns]").astype(np.int64)
        assert len(t) == len(nav) + len(fixes)
        assert np.all(np.diff(t) >= 0)
        is_fix = np.isfinite(ds["LATITUDE_GPS"].values)
        assert is_fix.sum() == len(fixes)
        # fix rows: the fix, at the surface, TIME_GPS = TIME, no attitude
        assert np.abs(t[is_fix] - fixes["t"].to_numpy()).max() < 1000  # float64 seconds: well under 1 us
        t_gps = ds["TIME_GPS"].values[is_fix].astype("datetime64[ns]").astype(np.int64)
        assert np.array_equal(t_gps, t[is_fix])
        np.testing.assert_array_equal(ds["LATITUDE"].values[is_fix], fixes["lat"].to_numpy())
        np.testing.assert_array_equal(ds["LONGITUDE_GPS"].values[is_fix], fixes["lon"].to_numpy())
        assert np.all(ds["DEPTH"].values[is_fix] == 0)
        assert np.isnan(ds["HEADING"].values[is_fix]).all()
        assert np.isnat(ds["TIME_GPS"].values[~is_fix]).all()
        # epoch rows: the solution as it was
        assert np.abs(t[~is_fix] - nav["t"].to_numpy()).max() < 1000
        np.testing.assert_array_equal(ds["LATITUDE"].values[~is_fix], nav["lat"].to_numpy())
        np.testing.assert_array_equal(ds["LONGITUDE"].values[~is_fix], nav["lon"].to_numpy())
        np.testing.assert_array_equal(ds["DEPTH"].values[~is_fix], nav["depth"].to_numpy())
        np.testing.assert_allclose(ds["HEADING"].values[~is_fix], nav["heading"].to_numpy() % 360, atol=2e-5)
        assert ds["HEADING"].values[~is_fix].min() >= 0 and ds["HEADING"].values[~is_fix].max() < 360
        np.testing.assert_allclose(ds["PITCH"].values[~is_fix], nav["pitch"].to_numpy(), atol=1e-5)
        np.testing.assert_allclose(ds["ROLL"].values[~is_fix], nav["roll"].to_numpy(), atol=1e-5)
        np.testing.assert_allclose(ds["POSITION_STD_NORTH"].values[~is_fix], nav["lat_std"].to_numpy(), rtol=1e-6)
        np.testing.assert_allclose(ds["POSITION_STD_EAST"].values[is_fix], fixes["h_std"].to_numpy(), rtol=1e-6)


def _degree_lengths(lat_deg):
    """Metres per degree of latitude and of longitude on WGS-84 (the cosine series), independent of
    gins.earth."""
    p = np.radians(lat_deg)
    m_lat = 111132.92 - 559.82 * np.cos(2 * p) + 1.175 * np.cos(4 * p) - 0.0023 * np.cos(6 * p)
    m_lon = 111412.84 * np.cos(p) - 93.5 * np.cos(3 * p) + 0.118 * np.cos(5 * p)
    return m_lat, m_lon


def test_position_uncertainty_in_degrees(exported):
    with open_og1(exported) as ds:
        lat = ds["LATITUDE"].values
        m_lat, m_lon = _degree_lengths(lat)
        ok = np.isfinite(ds["POSITION_STD_NORTH"].values)
        np.testing.assert_allclose(ds["LATITUDE_STD"].values[ok], ds["POSITION_STD_NORTH"].values[ok] / m_lat[ok],
                                   rtol=2e-6)
        np.testing.assert_allclose(ds["LONGITUDE_STD"].values[ok], ds["POSITION_STD_EAST"].values[ok] / m_lon[ok],
                                   rtol=2e-6)
        assert ds["LATITUDE_STD"].attrs["standard_name"] == "latitude standard_error"
        assert ds["LATITUDE_STD"].attrs["units"] == "degrees_north"
        assert ds["POSITION_STD_NORTH"].attrs["units"] == "m"


def test_dead_reckoning_flag(exported):
    nav, _, fixes = mission()
    with open_og1(exported) as ds:
        flag = ds["POSITIONING_METHOD"].values
        meanings = ds["POSITIONING_METHOD"].attrs["flag_meanings"].split()
        code = dict(zip(meanings, ds["POSITIONING_METHOD"].attrs["flag_values"].tolist(), strict=True))
        is_fix = np.isfinite(ds["LATITUDE_GPS"].values)
        assert np.array_equal(flag[is_fix], np.where(fixes["used"], code["gps_fix"], code["gps_fix_not_used"]))
        assert np.array_equal(flag[~is_fix], np.where(nav["underwater"], code["dead_reckoning_underwater"],
                                                      code["estimate_at_surface"]))
        assert (flag == code["gps_fix_not_used"]).sum() == 1


def test_depth_averaged_current_per_dive(exported):
    _, dives, _ = mission()
    with open_og1(exported) as ds:
        dive = ds["DIVE_NUMBER"].values
        assert set(dive[np.isfinite(dive)].astype(int)) == set(DIVES)
        for row in dives.itertuples():
            mine = dive == row.dive
            for var, val in (("WCUR_X", row.dac_e), ("WCUR_Y", row.dac_n), ("WCUR_X_STD", row.dac_e_std),
                             ("WCUR_Y_STD", row.dac_n_std)):
                np.testing.assert_allclose(ds[var].values[mine], val, rtol=1e-6, err_msg=var)
        assert ds["WCUR_X"].attrs["units"] == "m s-1"
        assert ds["WCUR_X"].attrs["standard_name"] == "eastward_sea_water_velocity"
        assert ds["WCUR_Y_STD"].attrs["standard_name"] == "northward_sea_water_velocity standard_error"


def test_phase_in_the_file(exported):
    with open_og1(exported) as ds:
        ph = np.nan_to_num(ds["PHASE"].values).astype(int)
        depth, dive, flag = ds["DEPTH"].values, ds["DIVE_NUMBER"].values, ds["POSITIONING_METHOD"].values
        assert set(ph[flag != 3]) == {3}                       # not underwater: surfacing
        for d in DIVES:
            idx = np.flatnonzero((dive == d) & (flag == 3))
            p = ph[idx]
            assert set(p) == {1, 2}
            k = np.flatnonzero(p == 2).max()
            assert np.all(p[:k + 1] == 2) and np.all(p[k + 1:] == 1)       # descent, then ascent
            assert depth[idx[k]] == depth[idx].max()                       # turning at the deepest epoch


# ---------------------------------------------------------------- kernels, by hand and by property

def test_phase_by_hand():
    from gins.export.og1 import phase

    depth = np.array([0.2, 3, 10, 20, 15, 5, 0.5, 4, 9, 8, np.nan, 0.1])
    under = np.array([0, 1, 1, 1, 1, 1, 0, 1, 1, 1, 1, 0], bool)
    assert phase(depth, under).tolist() == [3, 2, 2, 2, 1, 1, 3, 2, 2, 1, 1, 3]
    assert phase(np.array([np.nan, np.nan]), np.array([True, True])).tolist() == [0, 0]
    assert phase(np.array([]), np.array([], bool)).tolist() == []


@given(st.lists(st.tuples(st.floats(0, 1000), st.booleans()), max_size=60))
def test_phase_descends_then_ascends(rows):
    from gins.export.og1 import phase

    depth = np.array([r[0] for r in rows])
    under = np.array([r[1] for r in rows], bool)
    p = phase(depth, under)
    assert np.all(p[~under] == 3)
    i = 0
    while i < len(p):          # each underwater run: 2...2 1...1, the last 2 at the run's deepest
        if not under[i]:
            i += 1
            continue
        j = i
        while j < len(p) and under[j]:
            j += 1
        run, d = p[i:j], depth[i:j]
        k = np.flatnonzero(run == 2).max()
        assert np.all(run[:k + 1] == 2) and np.all(run[k + 1:] == 1)
        assert d[k] == d.max()
        i = j


@given(st.floats(-89, 89), st.floats(0, 5000))
def test_std_in_degrees_matches_the_degree_lengths(lat, s):
    from gins.export.og1 import std_m_to_deg

    s_lat, s_lon = std_m_to_deg(np.array([lat]), np.array([s]), np.array([s]))
    m_lat, m_lon = _degree_lengths(lat)
    assert s_lat[0] == pytest.approx(s / m_lat, rel=2e-6, abs=1e-15)
    assert s_lon[0] == pytest.approx(s / m_lon, rel=2e-6, abs=1e-15)


def test_dive_and_underwater_from_the_dives_table(tmp_path, run):
    """A solution without dive/underwater columns: both come from dives.parquet's spans, so the
    file is the same as with them."""
    nav, dives, fixes = mission()
    write_solution(tmp_path / "A" / "nav" / "dr", nav, dives, fixes)
    write_solution(tmp_path / "B" / "nav" / "dr", nav.drop(columns=["dive", "underwater", "depth"]), dives,
                   fixes.drop(columns=["dive", "used"]))
    (tmp_path / "meta.toml").write_text(META)
    for name in "AB":
        code, _, err = run("export", "og1", tmp_path / name, "-o", tmp_path / f"{name}.nc", "--meta",
                           tmp_path / "meta.toml")
        assert code == 0, err
    with open_og1(tmp_path / "A.nc") as a, open_og1(tmp_path / "B.nc") as b:
        for v in ("PHASE", "DEPTH", "LATITUDE", "TIME"):
            np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
        epoch = np.isnan(a["LATITUDE_GPS"].values)   # a fix's dive: the test's labels vs the spans
        for v in ("DIVE_NUMBER", "WCUR_X", "WCUR_Y_STD"):
            np.testing.assert_array_equal(a[v].values[epoch], b[v].values[epoch], err_msg=v)
        # without 'used' every fix counts as used
        fa, fb = a["POSITIONING_METHOD"].values, b["POSITIONING_METHOD"].values
        assert (fa == 2).sum() == 1 and (fb == 2).sum() == 0


# ---------------------------------------------------------------- compliance checkers

@pytest.mark.filterwarnings("ignore:The ioos_sos checker is deprecated:DeprecationWarning")
def test_oceangliders_and_cf_checkers_pass(exported, monkeypatch):
    """cc-plugin-og's checks (all but the vocabulary one, which downloads the NVS OG1 collection)
    and the CF-1.10 checks all score full marks."""
    pytest.importorskip("cc_plugin_og")
    requests = pytest.importorskip("requests")
    from compliance_checker.runner import CheckSuite

    def no_network(*a, **k):
        raise AssertionError("the checker tried the network")

    monkeypatch.setattr(requests.Session, "request", no_network)
    cs = CheckSuite()
    cs.load_all_available_checkers()
    ds = cs.load_dataset(str(exported))
    try:
        res = cs.run_all(ds, ["og:1.0", "cf:1.10"], skip_checks=["check_variables_og1_url"])
    finally:
        ds.close()
    assert set(res) == {"og:1.0", "cf:1.10"}
    og_checks = {g.name for g in res["og:1.0"][0]}
    assert {"Check for mandatory variables.", "Check for mandatory global attributes."} <= og_checks
    for suite, (groups, errors) in res.items():
        assert errors == {}, (suite, errors)
        bad = [(g.name, g.value, g.msgs) for g in groups
               if isinstance(g.value, tuple) and g.value[0] != g.value[1]]
        assert bad == [], suite


# ---------------------------------------------------------------- choosing the solution

def test_filter_choice(tmp_path, run):
    nav, dives, fixes = mission()
    (tmp_path / "meta.toml").write_text(META)
    write_solution(tmp_path / "OUT" / "nav" / "ekf-rk4", nav.iloc[:50], dives, fixes, {"filter": "ekf-rk4"})
    write_solution(tmp_path / "OUT" / "nav" / "dr", nav, dives, fixes, {"filter": "dr"})
    meta = ("--meta", tmp_path / "meta.toml")

    def filt(*args):
        code, stdout, err = run("export", "og1", *args, "-o", tmp_path / "m.nc", *meta)
        assert code == 0, err
        with open_og1(tmp_path / "m.nc") as ds:
            return json.loads(ds.attrs["gins_navigation"])["filter"], ds.sizes["N_MEASUREMENTS"]

    assert filt(tmp_path / "OUT") == ("dr", len(nav) + len(fixes))                  # dr by default
    assert filt(tmp_path / "OUT", "--filter", "ekf-rk4") == ("ekf-rk4", 50 + len(fixes))
    assert filt(tmp_path / "OUT" / "nav" / "ekf-rk4")[0] == "ekf-rk4"              # a solution folder itself
    shutil.rmtree(tmp_path / "OUT" / "nav" / "dr")
    assert filt(tmp_path / "OUT")[0] == "ekf-rk4"                                  # no dr: the first found
    code, _, err = run("export", "og1", tmp_path / "OUT", "--filter", "ukf", "-o", tmp_path / "x.nc", *meta)
    assert code == 2 and "no solution of filter 'ukf'" in err and "ekf-rk4" in err


# ---------------------------------------------------------------- bad input: one line, exit 2, nothing written

def _fails(run, tmp_path, out, meta, *extra):
    target = tmp_path / "bad.nc"
    code, stdout, err = run("export", "og1", out, "-o", target, "--meta", meta, *extra)
    assert code == 2, err
    assert err.startswith("gins: error: ") and err.count("\n") == 1, err
    assert not target.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".bad.nc")] == []
    return err


def test_missing_folder_and_tables(out, run):
    meta = out / "meta.toml"
    assert "no such folder" in _fails(run, out, out / "nope", meta)
    (out / "empty").mkdir()
    assert "no nav/ folder" in _fails(run, out, out / "empty", meta)
    for table in ("nav", "dives", "fixes"):
        p = out / "OUT" / "nav" / "dr" / f"{table}.parquet"
        p.rename(p.with_suffix(".away"))
        if table == "nav":   # no nav.parquet left: not a solution
            err = _fails(run, out, out / "OUT", meta, "--filter", "dr")
        else:
            err = _fails(run, out, out / "OUT", meta)
        assert f"{table}.parquet" in err, err
        p.with_suffix(".away").rename(p)


@pytest.mark.parametrize("table", ["nav", "dives", "fixes"])
def test_corrupt_and_incomplete_tables(out, run, table):
    meta, p = out / "meta.toml", out / "OUT" / "nav" / "dr" / f"{table}.parquet"
    good = p.read_bytes()
    p.write_bytes(good[: len(good) // 2])
    err = _fails(run, out, out / "OUT", meta)
    assert f"{table}.parquet: not a readable Parquet file" in err
    p.write_bytes(b"PAR1" + bytes(200))
    assert f"{table}.parquet" in _fails(run, out, out / "OUT", meta)
    col = {"nav": "lat_std", "dives": "dac_e", "fixes": "h_std"}[table]
    df = pq.read_table(io_bytes(good)).to_pandas().drop(columns=[col])
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), p)
    assert f"{table}.parquet: lacks the column(s) {col}" in _fails(run, out, out / "OUT", meta)
    df = pq.read_table(io_bytes(good)).to_pandas()
    df["t" if table != "dives" else "t_start"] = df["t" if table != "dives" else "t_start"].astype(float)
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), p)
    assert "must be integer" in _fails(run, out, out / "OUT", meta)


def io_bytes(b: bytes):
    return pa.BufferReader(b)


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


PI = '''[[contributors]]
name = "Jane Doe"
email = "jane.doe@example.org"
role = "PI"
role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0004/"
'''
INST = '''[[institutions]]
name = "Example Oceanographic Institute"
role = "Operator"
role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0003/"
'''

MISSING = [  # (what to remove, what the message names)
    ('serial_number = "sg167"\n', "platform.serial_number"),
    ('model = "Kongsberg Maritime Seaglider M1 glider"\n', "platform.model"),
    ('wmo_identifier = ""\n', "platform.wmo_identifier"),
    ("time = 2019-08-12T12:03:00+02:00\n", "deployment.time"),
    ("latitude = 47.7\n", "deployment.latitude"),
    ("longitude = -125.4\n", "deployment.longitude"),
    ('data_mode = "D"\n', "deployment.data_mode"),
    ('email = "jane.doe@example.org"\n', "the PI's email"),
    ('role_vocabulary = "http://vocab.nerc.ac.uk/collection/W08/current/CONT0004/"\n',
     "contributors[0].role_vocabulary"),
    (PI, 'role = "PI"'),
    (INST, "[[institutions]]"),
]


@pytest.mark.parametrize("line,named", MISSING, ids=[m[1] for m in MISSING])
def test_meta_lacking_a_mandatory_key_is_refused_by_name(out, run, line, named):
    (out / "bad.toml").write_text(_edit(META, line, ""))
    err = _fails(run, out, out / "OUT", out / "bad.toml")
    assert f"{out / 'bad.toml'}: lacks" in err and named in err, err


def test_meta_lacking_a_table(out, run):
    text = META.split("[deployment]")[0] + META.split('data_mode = "D"\n')[1]
    (out / "bad.toml").write_text(text)
    assert "lacks the table [deployment]" in _fails(run, out, out / "OUT", out / "bad.toml")


WRONG = [  # (old, new, what the message says)
    ('serial_number = "sg167"', "serial_number = 167", "platform.serial_number must be a string, not an integer"),
    ('wmo_identifier = ""', "wmo_identifier = 6801706", "platform.wmo_identifier must be a string"),
    ("depth_rating = 1000", 'depth_rating = "1000 m"', "platform.depth_rating must be an integer, not a string"),
    ("time = 2019-08-12T12:03:00+02:00", 'time = "2019-08-12T10:03:00Z"', "deployment.time must be a date-time"),
    ("time = 2019-08-12T12:03:00+02:00", "time = 2019-08-12T10:03:00", "without one"),
    ("time = 2019-08-12T12:03:00+02:00", "time = 2019-08-12", "deployment.time must be a date-time"),
    ("latitude = 47.7", 'latitude = "47.7"', "deployment.latitude must be a number, not a string"),
    ("latitude = 47.7", "latitude = true", "deployment.latitude must be a number, not a boolean"),
    ("latitude = 47.7", "latitude = 147.7", "deployment.latitude = 147.7: must be within [-90, 90]"),
    ("latitude = 47.7", "latitude = 1" + "0" * 400,
     "deployment.latitude = 100000000000... (401 digits): must be within"),   # once an internal error
    ('data_mode = "D"', 'data_mode = "delayed"', "deployment.data_mode = 'delayed': must be one of R"),
    ('name = "Jane Doe"', 'name = "Doe, Jane"', "holds a comma"),
    ('serial_number = "sg167"', 'serial_number = "sg 167"', "no spaces or slashes"),
    ('project = "gins tests"', 'id = "mine"', "attributes.id: gins derives"),
    ('project = "gins tests"', "project = [1, 2]", "attributes.project must be a string or a number, not an array"),
    ("[platform]", "platform = 3\n[attributes2]", "platform must be a table [platform]"),
    ('[[institutions]]', '[institutions]', "institutions must be an array of tables [[institutions]]"),
]


@pytest.mark.parametrize("old,new,says", WRONG, ids=[w[2][:40] for w in WRONG])
def test_meta_with_wrong_types_is_refused(out, run, old, new, says):
    (out / "bad.toml").write_text(_edit(META, old, new))
    err = _fails(run, out, out / "OUT", out / "bad.toml")
    assert f"{out / 'bad.toml'}: " in err and says in err, err


def test_meta_file_missing_or_not_toml(out, run):
    assert "no such file" in _fails(run, out, out / "OUT", out / "nope.toml")
    (out / "bad.toml").write_text("[platform\nserial_number = ")
    assert "not valid TOML" in _fails(run, out, out / "OUT", out / "bad.toml")
    (out / "bad.toml").write_bytes(b"\xff\xfe[platform]")
    assert "not valid TOML" in _fails(run, out, out / "OUT", out / "bad.toml")
    (out / "bad.toml").write_text(_edit(META, "latitude = 47.7", "latitude = 1" + "0" * 5000))   # once exit 70
    assert "not valid TOML (Exceeds the limit (4300 digits)" in _fails(run, out, out / "OUT", out / "bad.toml")


# ---------------------------------------------------------------- outputs: whole or nothing, never an input

def test_a_failed_export_leaves_the_previous_file(out, run):
    target = out / "m.nc"
    target.write_bytes(b"previous")
    (out / "OUT" / "nav" / "dr" / "fixes.parquet").write_bytes(b"junk")
    code, _, err = run("export", "og1", out / "OUT", "-o", target, "--meta", out / "meta.toml")
    assert code == 2 and "fixes.parquet" in err
    assert target.read_bytes() == b"previous"


def test_a_write_that_dies_leaves_nothing(out, run, monkeypatch):
    """Killed after the bytes went into the temporary file, before it took the target's place."""
    def dies(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", dies)
    code, _, err = run("export", "og1", out / "OUT", "-o", out / "m.nc", "--meta", out / "meta.toml")
    assert code == 130
    assert not (out / "m.nc").exists()
    assert [p.name for p in out.iterdir() if p.name.startswith(".m.nc")] == []


def test_output_over_an_input_is_refused(out, run):
    nav = out / "OUT" / "nav" / "dr" / "nav.parquet"
    before = nav.read_bytes()
    for target in (nav, out / "meta.toml", out / "OUT"):
        code, _, err = run("export", "og1", out / "OUT", "-o", target, "--meta", out / "meta.toml")
        assert code == 2 and "would overwrite the input" in err, err
    assert nav.read_bytes() == before


def test_the_file_is_netcdf4_with_the_output_name(exported):
    import netCDF4

    with netCDF4.Dataset(exported) as nc:
        assert nc.data_model == "NETCDF4"
        assert nc["TIME"].dtype == np.float64 and nc["TIME"].units == "seconds since 1970-01-01T00:00:00Z"
        assert nc["LATITUDE"].dtype == np.float64 and nc["HEADING"].dtype == np.float32
        assert nc["TRAJECTORY"].dtype is str
        assert nc.dimensions["N_MEASUREMENTS"].size == len(mission()[0]) + len(mission()[2])


def test_dive_of_and_underwater_of_by_hand():
    from gins.export.og1 import dive_of, underwater_of

    dives = pd.DataFrame({"dive": [7, 5], "t_start": [300, 100], "t_end": [400, 200], "t_down": [310, 110],
                          "t_up": [390, 190]})
    t = np.array([50, 100, 150, 200, 250, 300, 305, 350, 395, 400, 450])
    assert dive_of(t, dives).tolist() == [-1, 5, 5, 5, -1, 7, 7, 7, 7, 7, -1]
    assert underwater_of(t, dives).tolist() == [0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0]
    none = dives.iloc[:0]
    assert dive_of(t, none).tolist() == [-1] * len(t) and not underwater_of(t, none).any()
