"""`gins import slocum` on the real dbdreader logs: the glider's water velocity and DAC for the
segment, its angle of attack, the magnetic heading and the declination, checked against dbdreader."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from gins.io import read_log
from gins.units import NS
from tests.conftest import REALDATA

dbdreader = pytest.importorskip("dbdreader")
from gins.io.importers.slocum import read_files  # noqa: E402

SL = REALDATA / "slocum-dbdreader"
NAMES = ["amadeus-2014-204-05-000", "sebastian-2014-204-05-000"]
needs_real = pytest.mark.skipif(not all((SL / f"{n}.dbd").is_file() for n in NAMES),
                                reason=f"real Slocum logs not found in {SL}")


def _dbd(name):
    return dbdreader.DBD(str(SL / name), cacheDir=str(SL / "cac"))


def _get(d, name):
    t, v = d.get(name)
    return np.asarray(t, float), np.asarray(v, float)


@needs_real
@pytest.mark.parametrize("name", NAMES)
def test_water_velocity_and_vehicle_dac(name):
    lg = read_files([SL / f"{name}.dbd", SL / f"{name}.ebd"])
    d = _dbd(f"{name}.dbd")
    try:
        tz, z = _get(d, "m_depth")
        wx, vx = _get(d, "m_water_vx")
        _, vy = _get(d, "m_water_vy")
        fx, fvx = _get(d, "m_final_water_vx")
        _, fvy = _get(d, "m_final_water_vy")
        units = d.parameterUnits
    finally:
        d.close()
    assert units["m_water_vx"] == units["m_final_water_vx"] == "m/s"
    w = lg["water_velocity"]
    assert np.allclose(w["vx"], vx) and np.allclose(w["vy"], vy)
    assert np.array_equal(w["t"].to_numpy(), np.round(wx * 1e9).astype(np.int64))
    assert np.allclose(lg["water_velocity_final"]["vx"], fvx)
    # the segment's own estimate: logged after its last underwater sample, the final value first
    end = tz[z > 1.0][-1]
    if (fx > end).any():
        want = (fvx[fx > end][-1], fvy[fx > end][-1], "m_final_water_vx")
    else:
        want = (vx[wx > end][-1], vy[wx > end][-1], "m_water_vx")
    assert float(lg.meta["vehicle.dac_e"]) == pytest.approx(want[0], abs=1e-7)
    assert float(lg.meta["vehicle.dac_n"]) == pytest.approx(want[1], abs=1e-7)
    assert lg.meta["vehicle.dac_source"].startswith(want[2])
    # the file's first record repeats the previous segment's current: not this segment's
    assert wx[0] < tz[z > 1.0][0] and float(lg.meta["vehicle.dac_e"]) != vx[0]


@needs_real
def test_which_values_are_used():
    """sebastian: m_final_water only at the file's start (the previous segment), so the last m_water;
    amadeus: m_final_water after its dive."""
    assert read_files([SL / "sebastian-2014-204-05-000.dbd"]).meta["vehicle.dac_source"].startswith("m_water_vx")
    assert read_files([SL / "amadeus-2014-204-05-000.dbd"]).meta["vehicle.dac_source"].startswith("m_final_water_vx")


@needs_real
@pytest.mark.parametrize("name", NAMES)
def test_angle_of_attack_convention_and_meta(name):
    """The glider's horizontal speed is |m_depth_rate| / tan|m_pitch + u_angle_of_attack| (so its glide
    path is pitch + aoa, steeper than the nose: aoa has the pitch's sign); meta holds the median |aoa|."""
    d = _dbd(f"{name}.dbd")
    try:
        t, p, a, w, s = d.get_sync("m_pitch", "u_angle_of_attack", "m_depth_rate", "m_speed")
        tz, z = _get(d, "m_depth")
        ta, aa = _get(d, "u_angle_of_attack")
        units = d.parameterUnits
    finally:
        d.close()
    assert units["u_angle_of_attack"] == "rad"
    m = (np.abs(p) > np.radians(10)) & (s > 0.05) & np.isfinite(a)
    ratio = np.abs(w[m]) / np.tan(np.abs(p[m] + a[m])) / s[m]
    assert m.sum() > 300 and abs(np.median(ratio) - 1) < 1e-3 and np.percentile(np.abs(ratio - 1), 90) < 1e-3
    assert np.mean(np.sign(a[m]) == np.sign(p[m])) > 0.95
    lg = read_files([SL / f"{name}.dbd"])
    under = tz[z > 1.0]
    inside = (ta >= under[0]) & (ta <= under[-1]) & (aa != 0)
    assert float(lg.meta["flight.aoa_deg"]) == pytest.approx(np.median(np.degrees(np.abs(aa[inside]))))
    assert 2.0 < float(lg.meta["flight.aoa_deg"]) < 3.5 and float(lg.meta["flight.aoa_std_deg"]) < 1.0


@needs_real
def test_magnetic_heading_and_declination():
    lg = read_files([SL / "amadeus-2014-204-05-000.dbd"])
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    d = _dbd("amadeus-2014-204-05-000.dbd")
    try:
        _, mv = _get(d, "m_gps_mag_var")
        _, h = _get(d, "m_heading")
    finally:
        d.close()
    assert np.allclose(lg["ahrs"]["heading"], np.degrees(h) % 360)          # as logged: magnetic
    assert float(lg.meta["declination_deg"]) == pytest.approx(-np.degrees(np.median(mv[1:])))
    # the German Bight in 2014: IGRF 1.45 E; the glider's GPS table says 0.10 W (warned about)
    assert float(lg.meta["declination_igrf_deg"]) == pytest.approx(1.45, abs=0.05)
    assert any("IGRF-14" in q for q in lg.problems)


@pytest.mark.skipif(not (SL / "01600001.dbd").is_file(), reason=f"{SL / '01600001.dbd'} not found")
def test_declination_sign_against_igrf():
    """Where the declination is large (16.9 E by IGRF at this glider's fix) the sign of -m_gps_mag_var
    agrees: Slocum's mag_var is positive west."""
    lg = read_files([SL / "01600001.dbd"])
    decl, igrf = float(lg.meta["declination_deg"]), float(lg.meta["declination_igrf_deg"])
    assert igrf > 10 and abs(decl - igrf) < 2.0
    assert "vehicle.dac_e" not in lg.meta   # this file never goes underwater


@needs_real
def test_several_segments_and_cli(tmp_path, run):
    files = [SL / f"{n}.dbd" for n in NAMES]
    lg = read_files(files)
    segs = json.loads(lg.meta["segments"])
    assert [s["file"] for s in segs] == [f.name for f in files]
    assert "vehicle.dac_e" not in lg.meta and all("vehicle.dac_e" in s for s in segs)
    out = tmp_path / "sl"
    code, stdout, err = run("import", "slocum", SL / f"{NAMES[0]}.dbd", SL / f"{NAMES[0]}.ebd", "-o", out,
                            "--cache", SL / "cac")
    assert code == 0
    assert all(line.startswith("gins: warning: ") for line in err.strip().splitlines())
    back = read_log(out)
    assert {"water_velocity", "water_velocity_final", "ahrs", "depth", "gps"} <= set(back.streams)
    assert back.stream_meta["ahrs"]["heading_reference"] == "magnetic" and "flight.aoa_deg" in back.meta


# ------------------------------------------------------------ a file cut short or damaged
ALL = ["amadeus-2014-204-05-000.dbd", "amadeus-2014-204-05-000.ebd", "sebastian-2014-204-05-000.dbd",
       "sebastian-2014-204-05-000.ebd", "01600001.dbd"]


def _real_file(name):
    if not (SL / name).is_file():
        pytest.skip(f"{SL / name} not found")
    return SL / name


@pytest.mark.parametrize("name", ALL)
def test_whole_records_of_intact_files_against_dbdreader(name):
    """The record walk finds every record of an intact file (the files of 2014 end with 'X', the
    one of 2023 without it): as many as dbdreader's time stamps, and its first, which dbdreader skips."""
    from gins.io.importers.slocum import whole_records

    p = _real_file(name)
    d = dbdreader.DBD(str(p), cacheDir=str(SL / "cac"))
    try:
        n, end, wrong = whole_records(p.read_bytes(), d.fp_binary_start, d.n_state_bytes, d.byteSizes)
        t = d.get(d.timeVariable)[0]
    finally:
        d.close()
    assert wrong == ""
    assert n == len(t) + 1
    assert p.stat().st_size - end in (0, 1)   # at the end, or at its 'X'


def _cut_copy(tmp_path, name, keep: int) -> tuple:
    src = _real_file(name)
    data = src.read_bytes()
    p = tmp_path / name
    p.write_bytes(data[:keep] if keep > 0 else data[: len(data) + keep])
    return src, p


@pytest.mark.parametrize("name", ["amadeus-2014-204-05-000.dbd", "amadeus-2014-204-05-000.ebd", "01600001.dbd"])
@pytest.mark.parametrize("frac", [1 / 3, 0.5, 0.9])
def test_a_cut_file_warns_what_was_lost_and_reads_its_whole_records(tmp_path, name, frac):
    """A file cut short (once: imported with exit 0, a third of its samples and no warning) warns,
    naming the file, where it ends, how many whole records were read and after when it is lost; what
    is read is exactly the intact file's first samples (the cut record's bytes are not read as values)."""
    import re

    src = _real_file(name)
    size = src.stat().st_size
    _, p = _cut_copy(tmp_path, name, int(frac * size))
    full = read_files([src], str(SL / "cac"))
    got = read_files([p], str(SL / "cac"))
    cut = [q for q in got.problems if "cut short" in q]
    assert len(cut) == 1 and cut[0].startswith(f"{p}: cut short or damaged: it ends at byte {int(frac * size)}"), \
        got.problems
    m = re.search(r"its (\d+) whole records read, its last (\d+) bytes, what it logged after (\S+) lost", cut[0])
    assert m, cut[0]
    stream = "depth" if name.endswith(".dbd") else "ctd"
    a, f = got.streams[stream], full.streams[stream]
    assert 0 < len(a) < len(f)
    assert a.equals(f.iloc[: len(a)].reset_index(drop=True))
    if name == "amadeus-2014-204-05-000.dbd":   # m_depth in every record but the first, which dbdreader skips
        assert len(a) == int(m[1]) - 1
    last = pd.Timestamp(m[3]).value   # [ns]: the time said, to the second
    assert a.t.iloc[-1] < last + NS and f.t.iloc[len(a)] > last   # the first sample lost comes after it
    assert int(m[2]) < size * (1 - frac) + 10_000   # what is lost: the cut record and nothing before it


def test_a_cut_file_through_the_cli(tmp_path, run):
    """gins import slocum on a cut flight file: exit 0, one warning naming the file, a log written."""
    src, p = _cut_copy(tmp_path, "amadeus-2014-204-05-000.dbd", 701666 // 3)
    out = tmp_path / "o.mcap"
    code, _, err = run("import", "slocum", p, "-o", out, "--cache", SL / "cac")
    assert code == 0, err
    warned = [ln for ln in err.splitlines() if ln.startswith(f"gins: warning: {p}: cut short or damaged")]
    assert len(warned) == 1, err
    assert len(read_log(out, warn=False).streams["ahrs"]) == 288   # of 897


@pytest.mark.parametrize("keep", [405 + 10, 405 + 16 + 5, 2000])
def test_a_file_cut_before_its_first_whole_record_is_an_error(tmp_path, run, keep):
    """Cut inside its byte-order bytes, its first state bytes or its first record: nothing to read."""
    _, p = _cut_copy(tmp_path, "amadeus-2014-204-05-000.dbd", keep)
    code, _, err = run("import", "slocum", p, "-o", tmp_path / "o.mcap", "--cache", SL / "cac")
    assert code == 2, err
    assert err.strip().splitlines() == [err.strip()] and err.startswith(f"gins: error: {p}: cut short or damaged, "
                                                                        "no whole record"), err
    assert not (tmp_path / "o.mcap").exists()


def test_a_damaged_state_byte_is_said_and_the_records_before_it_read(tmp_path):
    """A flipped state byte changes its record's length: the walk finds the next byte opening no
    record and says so; the records before the damage are read."""
    src = _real_file("amadeus-2014-204-05-000.dbd")
    data = bytearray(src.read_bytes())
    data[59719] ^= 0x80   # a state byte of record 68 (found by hand: its record then overruns)
    p = tmp_path / src.name
    p.write_bytes(bytes(data))
    got = read_files([p], str(SL / "cac"))
    hit = [q for q in got.problems if "opens no record" in q]
    assert len(hit) == 1 and hit[0].startswith(f"{p}: cut short or damaged: byte "), got.problems
    full = read_files([src], str(SL / "cac")).streams["ahrs"]
    a = got.streams["ahrs"]
    assert 0 < len(a) < 100
    assert a.iloc[: len(a) - 2].equals(full.iloc[: len(a) - 2])   # (the damaged record's own values aside)


@pytest.mark.parametrize("crc", ["../../escaped", "/ABSOLUTE/escaped", "61b1780f/../../escaped"])
def test_a_header_crc_that_is_a_path_writes_nothing_outside(tmp_path, run, crc):
    """dbdreader names (and, for a file carrying its own sensor list, writes) ``<cache>/<crc>.cac``
    from the header's sensor_list_crc: once, a crafted ``../../escaped`` wrote escaped.cac two
    folders above the cache. Refused, nothing written."""
    src = _real_file("amadeus-2014-204-05-000.ebd")   # sensor_list_factored: 0, its list in the file
    data = src.read_bytes()
    i = data.index(b"sensor_list_crc:")
    j = data.index(b"\n", i)
    deep = tmp_path / "a" / "b"
    (deep / "cac").mkdir(parents=True)
    crc = crc.replace("/ABSOLUTE", str(tmp_path))
    p = deep / "x.ebd"
    p.write_bytes(data[:i] + f"sensor_list_crc:    {crc}".encode() + data[j:])
    code, _, err = run("import", "slocum", p, "-o", deep / "o.mcap", "--cache", deep / "cac")
    assert code == 2, err
    assert err.strip() == (f"gins: error: {p}: damaged Slocum header (sensor_list_crc {crc[:40]!r} is not a "
                           "hexadecimal CRC; it names the sensor-list cache file)")
    assert sorted(str(q.relative_to(tmp_path)) for q in tmp_path.rglob("*")) == ["a", "a/b", "a/b/cac", "a/b/x.ebd"]


def _header_with(data: bytes, n_tags: bytes, crc: bytes | None = None) -> bytes:
    """``data`` with its num_ascii_tags line replaced by ``n_tags`` (lines) and, if given, its CRC."""
    i = data.index(b"num_ascii_tags:")
    j = data.index(b"\n", i)
    data = data[:i] + n_tags + data[j:]
    if crc is not None:
        i = data.index(b"sensor_list_crc:")
        j = data.index(b"\n", i)
        data = data[:i] + b"sensor_list_crc:    " + crc + data[j:]
    return data


def test_a_crc_past_an_early_num_ascii_tags_writes_nothing_outside(tmp_path, run):
    """dbdreader takes the last num_ascii_tags it has read: an early ``num_ascii_tags: 4`` followed
    by the true count once hid the CRC line after it from the check, and ``../../escaped.cac`` was
    written two folders above the cache."""
    src = _real_file("amadeus-2014-204-05-000.ebd")   # its sensor list in the file: dbdreader writes the .cac
    data = src.read_bytes()
    i = data.index(b"num_ascii_tags:")
    n = int(data[i:data.index(b"\n", i)].split(b":")[1])
    deep = tmp_path / "a" / "b"
    (deep / "cac").mkdir(parents=True)
    p = deep / "x.ebd"
    p.write_bytes(_header_with(data, b"num_ascii_tags:    4\nnum_ascii_tags:    %d" % (n + 1), b"../../escaped"))
    code, _, err = run("import", "slocum", p, "-o", deep / "o.mcap", "--cache", deep / "cac")
    assert code == 2, err
    assert err.strip() == (f"gins: error: {p}: damaged Slocum header (sensor_list_crc '../../escaped' is not a "
                           "hexadecimal CRC; it names the sensor-list cache file)")
    assert sorted(str(q.relative_to(tmp_path)) for q in tmp_path.rglob("*")) == ["a", "a/b", "a/b/cac", "a/b/x.ebd"]


def test_a_count_that_dbdreader_never_reaches_is_refused(tmp_path):
    """``num_ascii_tags: 4`` on line 3, then ``num_ascii_tags: 2`` on line 4: dbdreader's count of
    lines read never equals the last count given, and its header loop never ends (it reads on past
    the end of the file). Refused before dbdreader sees it."""
    from gins.errors import InputError
    from gins.io.importers.slocum import check_header

    src = _real_file("amadeus-2014-204-05-000.dbd")
    p = tmp_path / "x.dbd"
    p.write_bytes(_header_with(src.read_bytes(), b"num_ascii_tags:    4\nnum_ascii_tags:    2"))
    with pytest.raises(InputError, match="no usable num_ascii_tags line"):
        check_header(p)
    check_header(src)   # the real file's header passes


@pytest.mark.parametrize("name", ALL)
def test_real_files_import_unchanged_with_an_uppercase_crc(tmp_path, name):
    """Every real file's header passes, and with its CRC in capitals (dbdreader lower-cases it to
    name the .cac) it imports the same samples."""
    src = _real_file(name)
    data = src.read_bytes()
    i = data.index(b"sensor_list_crc:")
    j = data.index(b"\n", i)
    key, _, crc = data[i:j].partition(b":")
    assert crc.strip() != crc.strip().upper()   # the test changes something
    p = tmp_path / src.name
    p.write_bytes(data[:i] + key + b":" + crc.upper() + data[j:])
    want = read_files([src], str(SL / "cac")).streams
    got = read_files([p], str(SL / "cac")).streams
    assert sorted(got) == sorted(want)
    assert all(got[k].equals(want[k]) for k in want)
