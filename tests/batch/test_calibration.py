"""A glider's magnetometer calibration, fitted once for its dives: the mission path's numbers, kept
under OUT, part of the options hash (a changed calibration runs the glider's dives again)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from gins import profile
from gins.io.parquet import read_stream

from .conftest import PROFILE, SG167, SG_DIVES, need_sg167
from .conftest import batch_cli as _batch


def _clone(ref, tmp_path: Path) -> tuple[Path, Path]:
    src, out = tmp_path / "fleet", tmp_path / "out"
    shutil.copytree(ref.src, src, symlinks=True)
    shutil.copytree(ref.out, out)
    return src, out


def _kept(out: Path) -> dict:
    return json.loads((out / "calibration" / "sg167.json").read_text())


def test_the_gliders_calibration_is_the_missions(ref, tmp_path):
    """gins pipeline on the same two dives fits the same calibration and gets the same DACs."""
    need_sg167()
    from gins.nav.dead_reckoning import DrOptions
    from gins.nav.mission import run_mission

    mission = run_mission([SG167 / f for f in SG_DIVES], profile.load(PROFILE), DrOptions(), str(tmp_path / "m"),
                          jobs=1)
    assert mission.calibration is not None and not mission.failed
    kept = _kept(ref.out)
    cal = ref.summary["calibrations"]["sg167"]
    assert cal["digest"] == kept["digest"] and cal["dives"] == ["p1670096", "p1670097"] and cal["error"] is None
    want = json.loads(json.dumps(mission.calibration, default=float))
    assert kept["record"] == want                       # the same fit, number for number
    assert kept["patch"]["mag"]["hard_iron_counts"] == list(mission.calibration["hard_iron"])
    # and the dives applied it: the batch's DACs are the mission's
    mine = read_stream(ref.out / "dives/glider=sg167/dives.parquet")[1].sort_values("dive").reset_index(drop=True)
    theirs = mission.dives.sort_values("dive").reset_index(drop=True)
    assert list(mine["dive"]) == list(theirs["dive"]) == [96, 97]
    for c in ("dac_e", "dac_n", "dac_e_std", "dac_n_std", "closure_e_m", "closure_n_m"):
        np.testing.assert_array_equal(mine[c].to_numpy(), theirs[c].to_numpy(), err_msg=c)
    m = pd.read_parquet(ref.out / "manifest.parquet").set_index("input")
    for rel in ("sg167/p1670096.nc", "sg167/p1670097.nc"):
        assert any(f"magnetometer calibrated once for glider sg167 from 2 dive(s) ({kept['digest']})" in w
                   for w in m.loc[rel, "warnings"]), rel
        meta = read_stream(ref.out / f"nav/glider=sg167/dive={rel[-5:-3]}/nav.parquet")[3]
        assert meta["batch.mag_calibration"] == kept["digest"]
        assert json.loads(meta["nav.dr"])["heading_source"] == "mag-profile"   # the shared fit, not its own


def test_kept_calibration_is_reused_and_a_changed_one_reruns_the_glider(ref, tmp_path):
    need_sg167()
    src, out = _clone(ref, tmp_path)
    p = out / "calibration" / "sg167.json"
    # made under another key (as if a dive had changed): fitted again, the same numbers, nothing re-run
    kept = _kept(out)
    p.write_text(json.dumps({**kept, "key": "0" * 16}))
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert s["processed"] == 0 and s["calibrations"]["sg167"]["digest"] == kept["digest"]
    assert _kept(out)["key"] == kept["key"]
    # a calibration whose numbers changed: the glider's dives run again with it, the others stay
    bent = json.loads(json.dumps(kept))
    bent["patch"]["mag"]["hard_iron_counts"][0] += 5.0
    p.write_text(json.dumps(bent))
    before = pd.read_parquet(out / "manifest.parquet").set_index("input")
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    m = pd.read_parquet(out / "manifest.parquet").set_index("input")
    assert sorted(s["calibrations"]) == ["sg167"] and s["calibrations"]["sg167"]["digest"] != kept["digest"]
    assert s["processed"] == 2
    assert set(m.loc[["sg167/p1670096.nc", "sg167/p1670097.nc"], "status"]) == {"done"}
    assert set(m.loc[["sg167/p1670096.nc", "sg167/p1670097.nc"], "options_sha"]).isdisjoint(
        set(before.loc[["sg167/p1670096.nc", "sg167/p1670097.nc"], "options_sha"]))
    assert m.loc["sim/dive0001.mcap", "status"] == "skipped"
    assert m.loc["sim/dive0001.mcap", "options_sha"] == before.loc["sim/dive0001.mcap", "options_sha"]
    old = read_stream(ref.out / "dives/glider=sg167/dives.parquet")[1]
    new = read_stream(out / "dives/glider=sg167/dives.parquet")[1]
    assert not np.array_equal(old["dac_e"].to_numpy(), new["dac_e"].to_numpy())   # applied: another heading


def test_no_shared_calibration_with_glider_from(tmp_path):
    """--glider-from names the glider only once a log is read: each dive fits its own."""
    need_sg167()
    from gins.batch import Settings, run_batch

    src = tmp_path / "fleet" / "x"
    src.mkdir(parents=True)
    (src / SG_DIVES[0]).symlink_to(SG167 / SG_DIVES[0])
    r = run_batch(src.parent, PROFILE, tmp_path / "out", jobs=1, settings=Settings(glider_from="speed_source"))
    assert r.rows[f"x/{SG_DIVES[0]}"]["glider"] == "hdm"   # (any key: the log's speed source)
    assert r.calibrations == {} and not (tmp_path / "out" / "calibration").exists()


def test_a_slocum_segment_is_what_gins_pipeline_gives(tmp_path):
    """A Slocum segment (flight file, science file, the cac/ sensor lists beside them) through the
    batch: the dr filter, dive number from the name, the mission path's DAC for the same segment."""
    import pytest

    d = SG167.parent / "slocum-dbdreader"
    if not d.is_dir():
        pytest.skip(f"real Slocum segments absent ({d})")
    pytest.importorskip("dbdreader")
    from gins.batch import run_batch
    from gins.nav.dead_reckoning import DrOptions
    from gins.nav.mission import run_mission

    src = tmp_path / "fleet" / "amadeus"
    src.mkdir(parents=True)
    for f in ("amadeus-2014-204-05-000.dbd", "amadeus-2014-204-05-000.ebd", "cac"):
        (src / f).symlink_to(d / f)
    r = run_batch(src.parent, PROFILE, tmp_path / "out", jobs=1)
    row = r.rows["amadeus/amadeus-2014-204-05-000.dbd"]
    assert (row["status"], row["kind"], row["filters"], row["dives"]) == ("done", "slocum", "dr", [0]), row["error"]
    mission = run_mission([src / "amadeus-2014-204-05-000.dbd"], profile.load(PROFILE), DrOptions(),
                          str(tmp_path / "m"), jobs=1)
    mine = read_stream(tmp_path / "out/dives/glider=amadeus/dives.parquet")[1]
    assert len(mine) == len(mission.dives) == 1
    for c in ("dac_e", "dac_n", "dac_e_std", "dac_n_std"):
        np.testing.assert_array_equal(mine[c].to_numpy(), mission.dives[c].to_numpy(), err_msg=c)


def test_a_damaged_dive_fails_alone_and_the_others_share_the_calibration(ref, tmp_path):
    need_sg167()
    from gins.batch import run_batch

    src = tmp_path / "fleet" / "sg167"
    src.mkdir(parents=True)
    for f in SG_DIVES:
        (src / f).symlink_to(SG167 / f)
    (src / "p1670098.nc").write_bytes((SG167 / "p1670095.nc").read_bytes()[:20000])   # truncated
    r = run_batch(src.parent, PROFILE, tmp_path / "out", jobs=1)
    assert r.rows["sg167/p1670098.nc"]["status"] == "failed" and "p1670098.nc" in r.rows["sg167/p1670098.nc"]["error"]
    assert [r.rows[f"sg167/{f}"]["status"] for f in SG_DIVES] == ["done", "done"]
    # fitted on the two readable dives: the reference fleet's calibration
    assert r.calibrations["sg167"].digest == ref.summary["calibrations"]["sg167"]["digest"]
    # (the record names the dives picked, the unreadable one too: gins.nav.mission's record)
    assert {"p1670096", "p1670097"} <= set(r.calibrations["sg167"].record["dives"])
