"""SRC as an fsspec URL: listed and hashed through fsspec, each input fetched by its worker; the
outputs the same bytes as from a local folder."""

from __future__ import annotations

import hashlib
import shutil
import uuid
from pathlib import Path

import pytest

from gins.batch import run_batch
from gins.batch.inputs import discover

from .conftest import PROFILE, tree_digest
from .conftest import batch_cli as _batch

fsspec = pytest.importorskip("fsspec")


def _local_fleet(tmp_path: Path, sim_logs) -> Path:
    """g1/dive0002.mcap (dr), g1/dive0003.mcap (truncated), g2/log0004/ (a Parquet log folder, dr)."""
    from gins.io import read_log, write_log

    src = tmp_path / "fleet"
    (src / "g1").mkdir(parents=True)
    (src / "g2").mkdir()
    shutil.copy(sim_logs["dr"], src / "g1" / "dive0002.mcap")
    shutil.copy(sim_logs["bad"], src / "g1" / "dive0003.mcap")
    write_log(read_log(sim_logs["dr"]), src / "g2" / "log0004")
    (src / "g2" / "notes.txt").write_text("not a log")
    return src


def _to_memory(src: Path) -> str:
    fs = fsspec.filesystem("memory")
    root = f"/fleet-{uuid.uuid4().hex[:8]}"
    for p in sorted(src.rglob("*")):
        if p.is_file():
            fs.pipe(f"{root}/{p.relative_to(src).as_posix()}", p.read_bytes())
    return f"memory://{root}"


def test_memory_url_source_gives_the_local_outputs(tmp_path, sim_logs):
    src = _local_fleet(tmp_path, sim_logs)
    url = _to_memory(src)
    local = run_batch(src, PROFILE, tmp_path / "local", jobs=1)
    got = run_batch(url, PROFILE, tmp_path / "remote", jobs=1)   # memory:// lives in this process: -j 1
    assert sorted(got.rows) == sorted(local.rows) == ["g1/dive0002.mcap", "g1/dive0003.mcap", "g2/log0004"]
    assert got.ignored == local.ignored == ["g2/notes.txt"]
    for rel, r in got.rows.items():
        assert (r["status"], r["dives"], r["input_sha256"]) == (local.rows[rel]["status"], local.rows[rel]["dives"],
                                                                local.rows[rel]["input_sha256"]), rel
    assert got.rows["g1/dive0002.mcap"]["input_sha256"] == hashlib.sha256(sim_logs["dr"].read_bytes()).hexdigest()
    bad = got.rows["g1/dive0003.mcap"]["error"]
    assert f"{url}/g1/dive0003.mcap" in bad and "truncated" in bad and "gins-batch-input-" not in bad
    assert tree_digest(tmp_path / "remote") == tree_digest(tmp_path / "local")
    again = run_batch(url, PROFILE, tmp_path / "remote", jobs=1)   # resumable by URL too
    assert again.processed == [] and again.counts()["skipped"] == 2


def test_file_url_source_and_output_on_the_pool(tmp_path, sim_logs):
    src = _local_fleet(tmp_path, sim_logs)
    run_batch(src, PROFILE, tmp_path / "local", jobs=1)
    code, _, _ = _batch(src.as_uri(), "-p", PROFILE, "-o", (tmp_path / "remote").as_uri(), "-j", 2)
    assert code == 1                                   # the truncated input
    assert tree_digest(tmp_path / "remote") == tree_digest(tmp_path / "local")


def test_url_listing_is_the_local_listing(tmp_path, sim_logs):
    src = _local_fleet(tmp_path, sim_logs)
    (src / "g1" / "_scratch").mkdir()
    (src / "g1" / "_scratch" / "x.mcap").write_bytes(b"")
    (src / ".hidden.mcap").write_bytes(b"")
    (src / "top.mcap").write_bytes(b"")
    a, ia = discover(src)
    b, ib = discover(_to_memory(src))
    assert [(i.rel, i.kind, i.folder_glider) for i in a] == \
           [(i.rel, i.kind, "fleet" if i.folder_glider.startswith("fleet-") else i.folder_glider) for i in b]
    assert ia == ib


def test_an_object_store_output_is_refused(tmp_path, sim_logs):
    src = _local_fleet(tmp_path, sim_logs)
    code, _, stderr = _batch(src, "-p", PROFILE, "-o", "memory://out", "-j", 1)
    assert code == 2 and stderr.startswith("gins: error: memory://out: the output folder must be a path")
    assert len(stderr.strip().splitlines()) == 1
    code, _, stderr = _batch("memory://no-such-fleet", "-p", PROFILE, "-o", tmp_path / "o", "-j", 1)
    assert code == 2 and "memory://no-such-fleet: no such folder" in stderr
