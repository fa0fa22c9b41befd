"""Finding a fleet's logs, their gliders, and their content hashes (computed here independently)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess

import pytest

from gins.batch.inputs import check_glider_id, discover, input_sha256
from gins.errors import InputError


def _fleet(tmp_path):
    src = tmp_path / "src"
    for p, data in {
        "sg1/p0010001.nc": b"nc1", "sg1/p0010002.nc": b"nc2", "sg1/notes.txt": b"x", "sg1/grid.nc": b"g",
        "sl1/seg-000.dbd": b"dbd", "sl1/seg-000.ebd": b"ebd", "sl1/cac/abc.cac": b"c",
        "sl1/lonely.ebd": b"sci only",
        "imu1/deploy/a.mcap": b"m", "imu1/logs/run1/imu.parquet": b"PAR1", "imu1/logs/run1/gps.parquet": b"PAR1x",
        "imu1/.hidden.mcap": b"h", "imu1/_scratch/b.mcap": b"s", "top.mcap": b"t",
    }.items():
        f = src / p
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(data)
    return src


def test_kinds_and_gliders(tmp_path):
    src = _fleet(tmp_path)
    inputs, ignored = discover(src)
    got = {i.rel: (i.kind, i.folder_glider, len(i.files)) for i in inputs}
    assert got == {
        "imu1/deploy/a.mcap": ("mcap", "imu1", 1),
        "imu1/logs/run1": ("parquet", "imu1", 1),
        "sg1/p0010001.nc": ("seaglider", "sg1", 1),
        "sg1/p0010002.nc": ("seaglider", "sg1", 1),
        "sl1/seg-000.dbd": ("slocum", "sl1", 2),
        "top.mcap": ("mcap", "src", 1),          # directly in SRC: the glider named after SRC
    }
    assert [i.rel for i in inputs] == sorted(got)
    assert sorted(ignored) == ["sg1/grid.nc", "sg1/notes.txt"]


def test_hash_of_a_file_is_its_sha256(tmp_path):
    src = _fleet(tmp_path)
    inp = next(i for i in discover(src)[0] if i.rel == "sg1/p0010001.nc")
    assert input_sha256(inp) == hashlib.sha256(b"nc1").hexdigest()
    if shutil.which("sha256sum"):
        out = subprocess.run(["sha256sum", inp.path], capture_output=True, text=True, check=True).stdout
        assert input_sha256(inp) == out.split()[0]


def _scheme(members: list[tuple[str, bytes]]) -> str:
    """The documented several-file hash, written out: name, NUL, 8-byte big-endian size, bytes."""
    blob = b"".join(n.encode() + b"\0" + len(d).to_bytes(8, "big") + d for n, d in sorted(members))
    return hashlib.sha256(blob).hexdigest()


def test_hash_of_a_folder_and_of_a_slocum_pair(tmp_path):
    src = _fleet(tmp_path)
    inputs = {i.rel: i for i in discover(src)[0]}
    assert input_sha256(inputs["imu1/logs/run1"]) == _scheme([("imu.parquet", b"PAR1"), ("gps.parquet", b"PAR1x")])
    assert input_sha256(inputs["sl1/seg-000.dbd"]) == _scheme([("seg-000.dbd", b"dbd"), ("seg-000.ebd", b"ebd")])
    before = input_sha256(inputs["imu1/logs/run1"])
    (src / "imu1/logs/run1/gps.parquet").write_bytes(b"PAR1y")
    assert input_sha256(inputs["imu1/logs/run1"]) != before


def test_glider_ids(tmp_path):
    assert check_glider_id("sg167") == "sg167"
    for bad in ("", "a b", "../x", "-x", "é", "x" * 65, "sim\n"):   # ("$" matches before a final newline)
        with pytest.raises(InputError):
            check_glider_id(bad)
    with pytest.raises(InputError, match="not a folder"):
        discover(tmp_path / "missing")

