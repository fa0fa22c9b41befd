"""gins batch end to end on a small fleet: manifest, dataset, resume, re-runs, failures, executors."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pytest
from click.testing import CliRunner

import gins
from gins import profile
from gins.batch import Settings, run_batch
from gins.cli.main import cli
from gins.io.parquet import read_stream

from .conftest import PROFILE, SG167, TRUE_CURRENT, has_sg167, make_fleet, need_sg167, tree_digest
from .conftest import batch_cli as _batch

SIM_ROWS = {"sim/dive0001.mcap": ("done", "ekf-rk4", [1]), "sim/dive0002.mcap": ("done", "dr", [2]),
            "sim/dive0003.mcap": ("failed", "", [])}
SG_ROWS = {"sg167/p1670096.nc": ("done", "dr", [96]), "sg167/p1670097.nc": ("done", "dr", [97])}


def _manifest(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "manifest.parquet").set_index("input")


def _clone(ref, tmp_path: Path) -> tuple[Path, Path]:
    src, out = tmp_path / "fleet", tmp_path / "out"
    shutil.copytree(ref.src, src, symlinks=True)
    shutil.copytree(ref.out, out)
    return src, out


def _expected_rows() -> dict:
    return {**SIM_ROWS, **(SG_ROWS if has_sg167() else {})}


def test_first_run_manifest(ref):
    expected = _expected_rows()
    assert ref.code == 1                      # one input failed
    s = ref.summary
    assert (s["done"], s["failed"], s["skipped"]) == (len(expected) - 1, 1, 0)
    m = _manifest(ref.out)
    assert sorted(m.index) == sorted(expected)
    prof_sha = profile.digest(profile.load(PROFILE))
    for rel, (status, filters, dives) in expected.items():
        r = m.loc[rel]
        assert r["status"] == status, rel
        assert r["filters"] == filters, rel
        assert list(r["dives"]) == dives, rel
        assert r["input_sha256"] == hashlib.sha256((ref.src / rel).read_bytes()).hexdigest()
        assert r["profile_sha"] == prof_sha and r["gins_version"] == gins.__version__
        assert r["glider"] == rel.split("/")[0]
        assert r["total_s"] >= r["read_s"] + r["filter_s"] + r["write_s"] - 1e-6
        for o in r["outputs"]:
            assert (ref.out / o).is_file(), o
    bad = m.loc["sim/dive0003.mcap"]
    assert "dive0003.mcap" in bad["error"] and "truncated" in bad["error"] and "\n" not in bad["error"]
    assert list(bad["outputs"]) == []
    assert [f["input"] for f in s["failures"]] == ["sim/dive0003.mcap"]


def _nav_dataset(out: Path) -> ds.Dataset:
    d = ds.dataset(out / "nav", format="parquet", partitioning="hive")
    schema = pa.unify_schemas([f.physical_schema for f in d.get_fragments()])
    return ds.dataset(out / "nav", format="parquet", partitioning="hive",
                      schema=schema.append(pa.field("glider", pa.string())).append(pa.field("dive", pa.int32())))


def test_dataset_reads_as_one_table(ref, sim_logs):
    from gins.io import read_log
    from gins.nav.dead_reckoning import DrOptions, run_dr

    m = _manifest(ref.out)
    nav = _nav_dataset(ref.out).to_table().to_pandas()
    counts = nav.groupby(["glider", "dive"]).size()
    for rel, r in m[m["status"] == "done"].iterrows():
        assert counts.loc[(r["glider"], int(r["dives"][0]))] == r["epochs"], rel
    # the sim glider's dr dive is what the dead-reckoning navigator gives for that log
    prof = profile.load(PROFILE)
    direct = run_dr(read_log(sim_logs["dr"]), prof, DrOptions())
    mine = nav[(nav["glider"] == "sim") & (nav["dive"] == 2)].reset_index(drop=True)
    assert (mine["filter"] == "dr").all()
    for c in ("t", "lat", "lon", "current_e", "current_n", "lat_std"):
        assert np.array_equal(mine[c].to_numpy(), direct.nav[c].to_numpy()), c
    ins = nav[(nav["glider"] == "sim") & (nav["dive"] == 1)]
    assert (ins["filter"] == "ekf-rk4").all() and ins["v_u"].notna().all()


def test_dive_table_dac_against_the_simulator_truth(ref):
    dv = ds.dataset(ref.out / "dives", format="parquet", partitioning="hive").to_table().to_pandas()
    sim = dv[dv["glider"] == "sim"]
    assert list(sim["dive"]) == [2] and list(sim["input"]) == ["sim/dive0002.mcap"]
    r = sim.iloc[0]
    # the smoothed DAC within 3 sigma of the scenario's true current (measured: +0.0502 +- 0.0064 east)
    assert abs(r["dac_e"] - TRUE_CURRENT[0]) < 3 * r["dac_e_std"]
    assert abs(r["dac_n"] - TRUE_CURRENT[1]) < 3 * r["dac_n_std"]
    if has_sg167():
        sg = dv[dv["glider"] == "sg167"].sort_values("dive")
        assert list(sg["dive"]) == [96, 97]
        # beside the basestation's own DAC, as the mission command reports it
        assert np.all(np.abs(sg["dac_e"] - sg["vehicle_dac_e"]) < 3 * sg["dac_e_std"] + 0.01)


def _dac_per_day_by_hand(out: Path) -> dict:
    """Mean DAC per glider per UTC day from each glider's file read on its own."""
    acc: dict = {}
    for f in sorted((out / "dives").glob("glider=*/dives.parquet")):
        g = f.parent.name.split("=", 1)[1]
        _, df, _, _ = read_stream(f)
        for _, r in df.iterrows():
            day = pd.Timestamp(int(r["t_start"]), unit="ns").strftime("%Y-%m-%d")
            acc.setdefault((g, day), []).append((r["dac_e"], r["dac_n"]))
    return {k: (len(v), float(np.mean([a for a, _ in v])), float(np.mean([b for _, b in v]))) for k, v in acc.items()}


def test_readme_query_dac_per_glider_per_day(ref):
    """The README's query (DAC per glider per day) done with pyarrow.dataset."""
    want = _dac_per_day_by_hand(ref.out)
    t = ds.dataset(ref.out / "dives", format="parquet", partitioning="hive").to_table()
    day = pc.strftime(pc.cast(t["t_start"], pa.timestamp("ns")), format="%Y-%m-%d")
    t = t.append_column("day", day)
    got = t.group_by(["glider", "day"]).aggregate([("dac_e", "count"), ("dac_e", "mean"), ("dac_n", "mean")])
    got = {(r["glider"], r["day"]): (r["dac_e_count"], r["dac_e_mean"], r["dac_n_mean"]) for r in got.to_pylist()}
    assert got.keys() == want.keys()
    for k in want:
        assert got[k][0] == want[k][0]
        assert got[k][1] == pytest.approx(want[k][1], rel=1e-12) and got[k][2] == pytest.approx(want[k][2], rel=1e-12)


def test_readme_query_with_duckdb(ref):
    """The README's DuckDB query itself, when DuckDB is installed (not a gins dependency)."""
    duckdb = pytest.importorskip("duckdb")
    want = _dac_per_day_by_hand(ref.out)
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    q = readme.split("<!-- begin:batch-query -->")[1].split("<!-- end:batch-query -->")[0]
    q = q.split("```sql")[1].split("```")[0].replace("out-fleet", str(ref.out))
    rows = duckdb.sql(q).fetchall()
    got = {(g, str(d)): (n, e, nn) for g, d, n, e, nn in rows}
    assert got.keys() == want.keys()
    for k in want:
        assert got[k][0] == want[k][0] and got[k][1] == pytest.approx(want[k][1], rel=1e-12)


def test_second_run_skips_what_is_done(ref, tmp_path):
    src, out = _clone(ref, tmp_path)
    before = tree_digest(out)
    mtimes = {p: (out / p).stat().st_mtime_ns for p in before}
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert code == 1
    assert s["processed"] == 0 and s["skipped"] == len(_expected_rows()) - 1 and s["failed"] == 1
    assert tree_digest(out) == before
    assert {p: (out / p).stat().st_mtime_ns for p in before} == mtimes   # not even rewritten
    m = _manifest(out)
    assert set(m["status"]) == {"skipped", "failed"}


def test_retry_failed_and_changed_input(ref, tmp_path, sim_logs):
    src, out = _clone(ref, tmp_path)
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json", "--retry-failed")
    s = json.loads(stdout)
    assert code == 1 and s["processed"] == 1 and s["failed"] == 1     # re-run, still broken
    (src / "sim" / "dive0003.mcap").write_bytes(sim_logs["dr"].read_bytes())   # repaired: new content
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert code == 0 and s["processed"] == 1 and s["failed"] == 0
    r = _manifest(out).loc["sim/dive0003.mcap"]
    assert r["status"] == "done" and list(r["dives"]) == [3] and pd.isna(r["error"])
    assert r["input_sha256"] == hashlib.sha256(sim_logs["dr"].read_bytes()).hexdigest()
    a = read_stream(out / "nav/glider=sim/dive=3/nav.parquet")[1]
    b = read_stream(out / "nav/glider=sim/dive=2/nav.parquet")[1]
    assert a.equals(b)   # the same log under another name: the same solution
    rest = {k: v for k, v in tree_digest(out).items() if "dive=3" not in k and "dives.parquet" not in k}
    assert rest == {k: v for k, v in tree_digest(ref.out).items() if "dives.parquet" not in k}


def test_changed_profile_reruns_everything(ref, tmp_path):
    src, out = _clone(ref, tmp_path)
    prof = profile.load(PROFILE)
    prof.setdefault("aiding", {})["heading_std_deg"] = 3.0
    p2 = tmp_path / "changed.toml"
    profile.save(prof, p2)
    code, stdout, _ = _batch(src, "-p", p2, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert code == 1 and s["processed"] == len(_expected_rows()) and s["skipped"] == 0
    m = _manifest(out)
    assert set(m["profile_sha"]) == {profile.digest(profile.load(p2))} != {profile.digest(profile.load(PROFILE))}
    new, old = tree_digest(out), tree_digest(ref.out)
    assert new.keys() == old.keys()
    assert new["nav/glider=sim/dive=2/nav.parquet"] != old["nav/glider=sim/dive=2/nav.parquet"]


def test_one_changed_dive_reruns_its_glider(ref, tmp_path):
    """A changed Seaglider dive changes its glider's shared magnetometer calibration (fitted on its
    dives): that glider's dives run again with it, the other gliders' stay."""
    need_sg167()
    src, out = _clone(ref, tmp_path)
    link = src / "sg167" / "p1670097.nc"
    link.unlink()
    os.symlink(SG167 / "p1670095.nc", link)        # the file changed: it now holds dive 95
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert sorted(s["calibrations"]) == ["sg167"] and s["calibrations"]["sg167"]["digest"] != \
        ref.summary["calibrations"]["sg167"]["digest"]
    assert s["processed"] == 2
    m = _manifest(out)
    r = m.loc["sg167/p1670097.nc"]
    assert r["status"] == "done" and list(r["dives"]) == [95]   # the number the file holds, not its name
    assert r["input_sha256"] == hashlib.sha256((SG167 / "p1670095.nc").read_bytes()).hexdigest()
    assert m.loc["sg167/p1670096.nc", "status"] == "done"       # the glider's new calibration
    assert set(m.loc[["sim/dive0001.mcap", "sim/dive0002.mcap"], "status"]) == {"skipped"}
    new, old = tree_digest(out), tree_digest(ref.out)
    assert "nav/glider=sg167/dive=95/nav.parquet" in new and "nav/glider=sg167/dive=97/nav.parquet" not in new
    assert new["nav/glider=sim/dive=2/nav.parquet"] == old["nav/glider=sim/dive=2/nav.parquet"]
    dv = read_stream(out / "dives/glider=sg167/dives.parquet")[1]
    assert list(dv["dive"]) == [95, 96]


def test_removed_input_leaves_the_dataset(ref, tmp_path):
    src, out = _clone(ref, tmp_path)
    (src / "sim" / "dive0002.mcap").unlink()
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert s["removed"] == ["sim/dive0002.mcap"] and s["processed"] == 0
    assert "sim/dive0002.mcap" not in _manifest(out).index
    assert not (out / "nav/glider=sim/dive=2").exists()
    assert not (out / "dives/glider=sim").exists()      # its only dive row is gone


def _manifest_sans_times(out: Path, src: Path) -> pd.DataFrame:
    """The manifest without durations and times, the source folder's path written SRC."""
    m = _manifest(out).drop(columns=["read_s", "filter_s", "write_s", "total_s", "cpu_s", "processed_at"])
    m["error"] = m["error"].str.replace(str(src), "SRC")
    m["warnings"] = [[w.replace(str(src), "SRC") for w in ws] for ws in m["warnings"]]
    return m


def test_pool_and_dask_give_the_same_bytes(ref, tmp_path, sim_logs):
    from distributed import Client, LocalCluster

    from gins.batch.executors import Dask

    src = make_fleet(tmp_path, sim_logs)      # another SRC path: the outputs hold none
    pool_out, dask_out = tmp_path / "pool", tmp_path / "dask"
    r1 = run_batch(src, PROFILE, pool_out, jobs=2)
    assert r1.executor == "pool" and r1.workers == 2
    # worker processes, as ``--dask local:N`` and a real cluster have them (threads of this process
    # share its module state with the tests around, which is not what a user runs)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        r2 = run_batch(src, PROFILE, dask_out, executor=Dask(client=client))
    assert r2.executor == "dask"
    want = tree_digest(ref.out)
    assert tree_digest(pool_out) == want
    # (the message says what each input came to, should the Dask run differ)
    assert tree_digest(dask_out) == want, {k: (r["status"], r.get("error")) for k, r in r2.rows.items()}
    want_m = _manifest_sans_times(ref.out, ref.src)
    pd.testing.assert_frame_equal(_manifest_sans_times(pool_out, src), want_m)
    pd.testing.assert_frame_equal(_manifest_sans_times(dask_out, src), want_m)


def test_cli_dask_local_cluster(ref, tmp_path, sim_logs):
    # (ref first: its run compiles the kernels into numba's cache, which the worker processes load)
    src = tmp_path / "fleet"
    (src / "sim").mkdir(parents=True)
    shutil.copy(sim_logs["dr"], src / "sim" / "dive0002.mcap")
    out = tmp_path / "out"
    code, stdout, stderr = _batch(src, "-p", PROFILE, "-o", out, "--dask", "local:1", "--json")
    assert code == 0, stderr
    s = json.loads(stdout)
    assert s["executor"] == "dask" and s["done"] == 1
    ref_out = tmp_path / "inline"
    run_batch(src, PROFILE, ref_out, jobs=1)
    assert tree_digest(out) == tree_digest(ref_out)


def _published(out: Path) -> bool:
    return bool(list((out / "nav").glob("glider=*/dive=*/nav.parquet")))


def _recorded(out: Path) -> bool:
    try:
        return (_manifest(out)["status"] == "done").any()
    except (FileNotFoundError, OSError, ValueError):
        return False


@pytest.mark.parametrize("moment", [_published, _recorded], ids=["first-file-published", "first-row-recorded"])
def test_kill_mid_run_leaves_a_consistent_manifest(ref, tmp_path, sim_logs, moment):
    src = make_fleet(tmp_path, sim_logs)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "gins.cli.main", "batch", str(src), "-p", str(PROFILE), "-o", str(out), "-j", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not moment(out) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL      # killed mid-run, not finished
    rows = _manifest(out)          # readable whatever the moment of the kill
    for rel, r in rows.iterrows():
        if r["status"] != "done":
            continue
        for o in r["outputs"]:     # a done row's files are there, and are its input's
            if o.startswith("nav/"):
                meta = read_stream(out / o)[3]
                assert meta.get("batch.input") == rel and meta.get("batch.input_sha256") == r["input_sha256"]
            else:
                dv = read_stream(out / o)[1]
                mine = dv[dv["input"] == rel]
                assert len(mine) == r["dive_rows"] and (mine["input_sha256"] == r["input_sha256"]).all()
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert code == 1 and s["done"] + s["skipped"] == len(_expected_rows()) - 1
    assert tree_digest(out) == tree_digest(ref.out)
    assert not (out / "_work" / "staging").exists()


def test_the_same_dive_twice_fails_both(tmp_path, sim_logs):
    need_sg167()
    src = make_fleet(tmp_path, sim_logs)
    (src / "sg167" / "copy").mkdir()
    os.symlink(SG167 / "p1670096.nc", src / "sg167" / "copy" / "p1670096.nc")
    out = tmp_path / "out"
    r = run_batch(src, PROFILE, out, jobs=1, settings=Settings())
    m = r.rows
    a, b = m["sg167/p1670096.nc"], m["sg167/copy/p1670096.nc"]
    assert a["status"] == b["status"] == "failed"
    assert "sg167/copy/p1670096.nc" in a["error"] and "sg167/p1670096.nc" in b["error"]
    assert m["sg167/p1670097.nc"]["status"] == "done"
    assert not (out / "nav/glider=sg167/dive=96").exists()
    dv = read_stream(out / "dives/glider=sg167/dives.parquet")[1]
    assert list(dv["dive"]) == [97]


def test_glider_from_a_metadata_key(tmp_path, sim_logs):
    src = tmp_path / "fleet"
    (src / "folder-a").mkdir(parents=True)
    shutil.copy(sim_logs["dr"], src / "folder-a" / "dive0002.mcap")
    out = tmp_path / "out"
    r = run_batch(src, PROFILE, out, jobs=1, settings=Settings(glider_from="sim.scenario"))
    assert r.rows["folder-a/dive0002.mcap"]["glider"] == "glider-sawtooth"
    assert (out / "nav/glider=glider-sawtooth/dive=2/nav.parquet").is_file()
    r = run_batch(src, PROFILE, tmp_path / "out2", jobs=1, settings=Settings(glider_from="no.such.key"))
    row = r.rows["folder-a/dive0002.mcap"]
    assert row["status"] == "failed" and "no metadata key 'no.such.key'" in row["error"]


def test_progress_on_stderr_and_quiet(tmp_path, sim_logs):
    src = tmp_path / "fleet"
    (src / "g1").mkdir(parents=True)
    shutil.copy(sim_logs["bad"], src / "g1" / "bad.mcap")
    code, stdout, stderr = _batch(src, "-p", PROFILE, "-o", tmp_path / "o1", "-j", 1)
    assert code == 1
    assert "gins batch: g1/bad.mcap failed:" in stderr and "1/1 inputs: 0 done, 1 failed, 0 skipped" in stderr
    assert "failed: g1/bad.mcap:" in stdout and stdout.splitlines()[0].split()[:3] == ["glider", "inputs", "done"]
    res = CliRunner().invoke(cli, ["-q", "batch", str(src), "-p", str(PROFILE), "-o", str(tmp_path / "o2")])
    assert res.exit_code == 1 and res.stderr == ""


@pytest.mark.parametrize("args, message, one_line", [
    (["{tmp}/nope", "-o", "{tmp}/o"], "no such folder", True),
    (["{src}", "-o", "{src}/out"], "would overwrite the input", True),
    (["{src}", "-o", "{tmp}/foreign"], "not a gins batch output", True),
    (["{src}", "-o", "{tmp}/o", "--dask", "local:0"], "local:N", True),
    (["{src}", "-o", "{tmp}/o", "--dask", "bogus"], "not a scheduler address", True),
    (["{src}", "-o", "{tmp}/o", "--dask", "http://x:1"], "not a scheduler address", True),
    (["{src}", "-o", "{tmp}/o", "--dask", "tcp://127.0.0.1:1"], "cannot reach the scheduler", True),
    (["{src}", "-o", "{tmp}/o"], "no logs found", True),      # an empty SRC never empties the dataset
    (["{src}", "-o", "{tmp}/o", "--filters", "ekf,bogus"], "unknown filter", False),   # click's usage error
    (["{src}", "-o", "{tmp}/o", "-j", "2", "--dask", "local:1"], "not both", False),
])
def test_bad_usage_exits_2(tmp_path, args, message, one_line):
    src = tmp_path / "src"
    (src / "g").mkdir(parents=True)
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "thesis.tex").write_text("mine")
    argv = [a.format(tmp=tmp_path, src=src) for a in args]
    code, stdout, stderr = _batch(argv[0], "-p", PROFILE, *argv[1:])
    assert code == 2, stderr
    assert message in stderr and "Traceback" not in stderr
    if one_line:
        assert stderr.strip().splitlines() == [stderr.strip()] and stderr.startswith("gins: error: ")
    assert (tmp_path / "foreign" / "thesis.tex").read_text() == "mine"


@pytest.mark.parametrize("address", ["bogus", "http://x:1", "local:1"])
def test_dask_leaves_the_process_scheduler_alone(address):
    """A default Dask client sets ``dask.config`` ``scheduler`` for the whole process, and one
    whose connection failed never unsets it: a later xarray computation (``gins export og1``
    in the same process) then failed with 'Requested dask.distributed scheduler but no Client
    active'."""
    import dask

    from gins.batch.executors import Dask
    from gins.errors import InputError

    before = dask.config.get("scheduler", None)
    try:
        Dask(address).close()
    except InputError:
        pass
    assert dask.config.get("scheduler", None) == before


def _numbered(src_log: Path, dst: Path, dive: int) -> None:
    from gins.io import read_log, write_log

    lg = read_log(src_log)
    lg.meta["dive"] = str(dive)
    write_log(lg, dst)


def test_a_dive_taken_over_by_another_input_is_kept(tmp_path, sim_logs):
    """b.mcap was dive 5 and becomes dive 6; a new a.mcap is dive 5 and finishes first: b's clean-up
    of its old dive 5 must leave a's file alone."""
    src = tmp_path / "fleet"
    (src / "g").mkdir(parents=True)
    _numbered(sim_logs["dr"], src / "g" / "b.mcap", 5)
    out = tmp_path / "out"
    r = run_batch(src, PROFILE, out, jobs=1)
    assert r.rows["g/b.mcap"]["dives"] == [5]
    _numbered(sim_logs["dr"], src / "g" / "b.mcap", 6)
    _numbered(sim_logs["dr"], src / "g" / "a.mcap", 5)
    r = run_batch(src, PROFILE, out, jobs=1)
    assert (r.rows["g/a.mcap"]["status"], r.rows["g/a.mcap"]["dives"]) == ("done", [5])
    assert (r.rows["g/b.mcap"]["status"], r.rows["g/b.mcap"]["dives"]) == ("done", [6])
    assert read_stream(out / "nav/glider=g/dive=5/nav.parquet")[3]["batch.input"] == "g/a.mcap"
    assert read_stream(out / "nav/glider=g/dive=6/nav.parquet")[3]["batch.input"] == "g/b.mcap"
    assert list(read_stream(out / "dives/glider=g/dives.parquet")[1]["dive"]) == [5, 6]


def test_deleted_output_is_made_again(ref, tmp_path):
    src, out = _clone(ref, tmp_path)
    (out / "nav/glider=sim/dive=2/nav.parquet").unlink()
    code, stdout, _ = _batch(src, "-p", PROFILE, "-o", out, "-j", 1, "--json")
    s = json.loads(stdout)
    assert s["processed"] == 1 and _manifest(out).loc["sim/dive0002.mcap", "status"] == "done"
    assert tree_digest(out) == tree_digest(ref.out)


def test_a_damaged_manifest_is_refused_not_overwritten(ref, tmp_path):
    src, out = _clone(ref, tmp_path)
    (out / "manifest.parquet").write_bytes(b"not parquet")
    code, _, stderr = _batch(src, "-p", PROFILE, "-o", out, "-j", 1)
    assert code == 2 and stderr.startswith("gins: error: ") and "manifest.parquet" in stderr
    assert (out / "manifest.parquet").read_bytes() == b"not parquet"


def test_report_a_row_per_glider(ref):
    rep = json.loads((ref.out / "report" / "report.json").read_text())
    g = {e["glider"]: e for e in rep["gliders"]}
    assert (g["sim"]["inputs"], g["sim"]["ok"], g["sim"]["failed"], g["sim"]["dives"]) == (3, 2, 1, 2)
    dv = read_stream(ref.out / "dives/glider=sim/dives.parquet")[1]
    assert g["sim"]["filter"] == "dr" and g["sim"]["dac_e"] == pytest.approx(dv["dac_e"].mean(), rel=1e-12)
    assert [f["input"] for f in rep["failures"]] == ["sim/dive0003.mcap"]
    assert "sim/dive0003.mcap" in (ref.out / "report" / "report.html").read_text()


class _Tty:
    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_on_a_terminal(monkeypatch):
    """On a terminal: rich's bar (gins.cli.terminal.Progress) over the inputs with the done/failed
    counts, the count of inputs, the rate and the time left; a failure on a line of its own above
    it; the calibrations' bar before (review: batch drew its own [####....] bar, no rate, no ETA)."""
    import re

    from gins.cli.batch import _Progress

    monkeypatch.setenv("COLUMNS", "120")
    tty = _Tty()
    p = _Progress(quiet=False, stream=tty)
    p({"stage": "calibration", "done": 1, "total": 1, "glider": "sg167", "error": None})
    p({"done": 1, "failed": 0, "skipped": 2, "total": 8, "input": "g/a.mcap", "error": None})
    p({"done": 1, "failed": 1, "skipped": 2, "total": 8, "input": "g/b.mcap", "error": "g/b.mcap: truncated"})
    p.close()
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", tty.text)   # the terminal's control sequences out
    frames = [f for f in re.split(r"[\r\n]", text) if f.strip()]
    assert "[#" not in text
    assert any(f.startswith("gins batch: magnetometer calibrations") and "1/1 gliders" in f for f in frames)
    assert "gins batch: g/b.mcap failed: g/b.mcap: truncated" in frames     # a line of its own
    last = frames[-1]
    assert last.startswith("gins batch: 1 done, 1 failed, 2 skipped") and "4/8 inputs" in last
    assert re.search(r"[0-9.e+]+ inputs/s", last) and re.search(r"eta\s+\d+:\d\d:\d\d", last), last
    assert "━" in last                                                       # rich's bar
    assert frames.index("gins batch: g/b.mcap failed: g/b.mcap: truncated") < len(frames) - 1


def test_progress_plain_and_quiet():
    """Not a terminal: plain lines (a failure each, the counts at most every 2 s and at the end), no
    control sequences; quiet: nothing."""
    import io

    from gins.cli.batch import _Progress

    class Pipe(io.StringIO):
        def isatty(self):
            return False

    for quiet in (False, True):
        out = Pipe()
        p = _Progress(quiet=quiet, stream=out)
        p({"stage": "calibration", "done": 1, "total": 1, "glider": "sg167", "error": "no mag"})
        p({"done": 0, "failed": 1, "skipped": 0, "total": 2, "input": "g/a.mcap", "error": "g/a.mcap: bad"})
        p({"done": 1, "failed": 1, "skipped": 0, "total": 2, "input": "g/b.mcap", "error": None})
        p.close()
        if quiet:
            assert out.getvalue() == ""
            continue
        assert out.getvalue().splitlines() == [
            "gins batch: glider sg167: no shared magnetometer calibration (no mag); each dive fits its own",
            "gins batch: magnetometer calibrations: 1/1 gliders",
            "gins batch: g/a.mcap failed: g/a.mcap: bad",
            "gins batch: 2/2 inputs: 1 done, 1 failed, 0 skipped"]


def test_changed_settings_rerun(tmp_path, sim_logs):
    """Another --surface-drift: the same input and profile, other outputs: run again."""
    src = tmp_path / "fleet"
    (src / "g").mkdir(parents=True)
    shutil.copy(sim_logs["dr"], src / "g" / "dive0002.mcap")
    out = tmp_path / "out"
    a = run_batch(src, PROFILE, out, jobs=1)
    first = tree_digest(out)
    b = run_batch(src, PROFILE, out, jobs=1, settings=Settings(surface_drift="none"))
    assert b.processed == ["g/dive0002.mcap"]
    assert b.rows["g/dive0002.mcap"]["options_sha"] != a.rows["g/dive0002.mcap"]["options_sha"]
    assert tree_digest(out)["nav/glider=g/dive=2/nav.parquet"] != first["nav/glider=g/dive=2/nav.parquet"]
    c = run_batch(src, PROFILE, out, jobs=1, settings=Settings(surface_drift="none"))
    assert c.processed == [] and c.rows["g/dive0002.mcap"]["status"] == "skipped"


def test_a_log_with_stamps_out_of_order_is_aligned_first(tmp_path, sim_logs):
    """A dr log whose ahrs stamps come out of order and twice: aligned (sorted, duplicates dropped)
    as gins pipeline does, so the same solution as the clean log (unaligned: another DAC)."""
    from gins.io import read_log, write_log

    src = tmp_path / "fleet"
    (src / "g").mkdir(parents=True)
    shutil.copy(sim_logs["dr"], src / "g" / "dive0002.mcap")
    lg = read_log(sim_logs["dr"])
    a = lg["ahrs"]
    lg.streams["ahrs"] = a.iloc[np.r_[0:500, 560:440:-1, 560:len(a), 1000:1001]].reset_index(drop=True)
    (src / "h").mkdir()
    write_log(lg, src / "h" / "dive0002.mcap")
    r = run_batch(src, PROFILE, tmp_path / "out", jobs=1)
    assert {k: v["status"] for k, v in r.rows.items()} == {"g/dive0002.mcap": "done", "h/dive0002.mcap": "done"}
    clean = read_stream(tmp_path / "out/nav/glider=g/dive=2/nav.parquet")[1]
    shuffled = read_stream(tmp_path / "out/nav/glider=h/dive=2/nav.parquet")[1]
    pd.testing.assert_frame_equal(clean, shuffled)
