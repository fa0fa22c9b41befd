"""The paths a batch run takes from its manifest (an input of the next run, in the output folder)
never leave the output folder: once, a manifest whose row listed ``nav/../../victim.txt`` made
``gins batch`` delete that file beside the output folder when its input was removed."""

from __future__ import annotations

import shutil

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gins.batch import manifest, partition
from gins.errors import InputError

from .conftest import PROFILE
from .conftest import batch_cli as _batch

GOOD = "nav/glider=sim/dive=2/nav.parquet"


def _row(**kw) -> dict:
    row = {f.name: None for f in manifest.SCHEMA}
    row.update(glider="sim", input="sim/dive0002.mcap", status="done", dives=[2], outputs=[GOOD], warnings=[])
    row.update(kw)
    return row


def _write(path, *rows) -> None:
    pq.write_table(pa.Table.from_pylist(list(rows), schema=manifest.SCHEMA), path)


@pytest.mark.parametrize("bad", ["nav/../../victim.txt", "/etc/passwd", "nav/glider=../dive=1/nav.parquet",
                                 "nav/glider=sim/dive=2/nav.parquet/../../../../x", GOOD + "\n",
                                 "dives/glider=sim/../../x/dives.parquet"])
def test_a_manifest_naming_a_file_outside_the_dataset_is_refused(tmp_path, bad):
    p = tmp_path / manifest.NAME
    _write(p, _row(), _row(input="sim/dive0003.mcap", outputs=[GOOD, bad]))
    with pytest.raises(InputError, match=r"names .*not a file of the dataset"):
        manifest.read(p)


@pytest.mark.parametrize("glider", ["..", "../x", "a/b", ""])
def test_a_manifest_with_a_glider_that_is_no_partition_name_is_refused(tmp_path, glider):
    p = tmp_path / manifest.NAME
    _write(p, _row(glider=glider, outputs=[]))
    with pytest.raises(InputError, match="glider"):
        manifest.read(p)


def test_a_good_manifest_reads(tmp_path):
    p = tmp_path / manifest.NAME
    both = [GOOD, "dives/glider=sim/dives.parquet"]
    _write(p, _row(outputs=both), _row(input="sim/dive0003.mcap", glider=None, status="failed", outputs=[],
                                       dives=[]))
    rows, _ = manifest.read(p)
    assert rows["sim/dive0002.mcap"]["outputs"] == both


def test_remove_never_leaves_the_output_folder(tmp_path):
    out = tmp_path / "out"
    (out / "nav" / "glider=sim" / "dive=2").mkdir(parents=True)
    (out / GOOD).write_text("x")
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "nav.parquet").write_text("precious")
    (out / "nav" / "glider=link").symlink_to(outside)   # a link out of the output folder
    partition.remove(out, ["nav/../../victim.txt", str(victim), "nav/glider=link/nav.parquet", GOOD])
    assert victim.read_text() == "precious" and (outside / "nav.parquet").read_text() == "precious"
    assert not (out / GOOD).exists() and not (out / "nav" / "glider=sim").exists()


def test_batch_on_a_tampered_manifest_deletes_nothing_outside(ref, tmp_path):
    """The run that removes a deleted input's outputs, on a manifest whose row lists a file beside
    the output folder: exit 2, one line naming the manifest, the file kept."""
    src, out = tmp_path / "fleet", tmp_path / "out"
    shutil.copytree(ref.src, src, symlinks=True)
    shutil.copytree(ref.out, out)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    table = pq.read_table(out / manifest.NAME)
    rows = table.to_pylist()
    for r in rows:
        r["outputs"] = [*r["outputs"], "nav/../../victim.txt"]
    pq.write_table(pa.Table.from_pylist(rows, schema=table.schema), out / manifest.NAME)
    (src / "sim" / "dive0002.mcap").unlink()
    code, _, err = _batch(src, "-p", PROFILE, "-o", out, "-j", 1)
    assert code == 2, err
    assert err.startswith(f"gins: error: {out / manifest.NAME}: the row of ") and len(err.strip().splitlines()) == 1
    assert victim.read_text() == "precious"


def test_remove_skips_a_loop_of_links(tmp_path):
    """A loop of links in the output folder (a damaged folder) is not followed: once, pathlib's
    resolve raised from ``remove`` (an internal error)."""
    out = tmp_path / "out"
    (out / "nav" / "glider=sim" / "dive=2").mkdir(parents=True)
    (out / GOOD).write_text("x")
    (out / "nav" / "glider=a").symlink_to("glider=b")
    (out / "nav" / "glider=b").symlink_to("glider=a")
    partition.remove(out, ["nav/glider=a/dive=1/nav.parquet", GOOD])
    assert not (out / GOOD).exists()
    assert (out / "nav" / "glider=a").is_symlink() and (out / "nav" / "glider=b").is_symlink()
