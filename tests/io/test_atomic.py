"""Outputs appear complete or not at all: SIGKILL mid-write, stale temporaries, paths."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gins.io import Log, read_log, write_log
from gins.io.atomic import _host, atomic_dir, atomic_file, clean_stale, scratch_dir
from tests.conftest import T0, make_log

ROOT = Path(__file__).resolve().parents[2]

# Runs the gins CLI with a pause planted inside the atomic write, after some output
# bytes are in the temporary (the first Parquet file of a folder, or the first row group
# of a stream written as it is made; the chunks of an MCAP),
# and says so on stdout: the test kills it there, mid-write, every time.
_PAUSED = textwrap.dedent("""
    import sys, time
    import gins.io.mcap_file as mf, gins.io.parquet as pq

    def pause():
        print("MID-WRITE", flush=True)
        time.sleep(60)

    orig_stream, orig_chunks, orig_rows = pq.write_stream, mf.McapWriter._write_chunks, pq.StreamWriter.write
    def write_stream(*a, **k):
        orig_stream(*a, **k)
        pause()
    def write_rows(self, df):   # a stream written as it is made (gins process)
        orig_rows(self, df)
        self._flush()
        pause()
    def write_chunks(self):
        orig_chunks(self)
        self.f.flush()
        pause()
    where = sys.argv[1]
    if where in ("any", "parquet"):
        pq.write_stream = write_stream
        pq.StreamWriter.write = write_rows
    if where in ("any", "mcap"):
        mf.McapWriter._write_chunks = write_chunks
    from gins.cli.main import cli
    sys.argv = ["gins", *sys.argv[2:]]
    cli()
""")


def _digest(path: Path) -> str | None:
    if not path.exists():
        return None
    h = hashlib.sha256()
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    for f in files:
        if f.is_file():
            h.update(f.relative_to(path.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _leftovers(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(f".{path.name}."))


def _kill_mid_write(args: list[str], cwd: Path, where: str = "any") -> None:
    proc = subprocess.Popen([sys.executable, "-c", _PAUSED, where, *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()  # blocks until the pause (or the end: then the test fails)
        assert line.strip() == "MID-WRITE", proc.stderr.read()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL


@pytest.mark.parametrize("out_name", ["out.mcap", "out_pq"])
def test_convert_killed_mid_write(tmp_path, run, out_name):
    src = tmp_path / "in.mcap"
    write_log(make_log(400), src)
    out = tmp_path / out_name
    # 1. no previous version: killed mid-write leaves nothing at the path
    _kill_mid_write(["convert", str(src), str(out)], tmp_path)
    assert not out.exists()
    assert _leftovers(out)  # the dead run's temporary is there...
    # 2. a complete run (in this process): the output, and the dead run's temporary gone
    code, _, err = run("convert", src, out)
    assert code == 0, err
    before = _digest(out)
    assert before is not None and _leftovers(out) == []
    # 3. killed again: the previous complete version is untouched
    _kill_mid_write(["convert", str(src), str(out), "--stream", "imu"], tmp_path)
    assert _digest(out) == before
    assert set(read_log(out).streams) == set(make_log(400).streams)
    # 4. and the next complete run replaces it, leaving nothing beside it
    code, _, err = run("convert", src, out, "--stream", "imu")
    assert code == 0, err
    assert set(read_log(out).streams) == {"imu"}
    assert _leftovers(out) == []


def test_process_killed_mid_write(tmp_path, run):
    """gins process on the bundled trolley log (numba compiles on the first run: slow once)."""
    log = ROOT / "sample_logs" / "trolley-rect.mcap"
    prof = ROOT / "calibration" / "estimated.toml"
    out = tmp_path / "nav"
    args = ["process", str(log), "-p", str(prof), "-o", str(out)]
    code, _, err = run(*args)
    assert code == 0, err
    before = _digest(out)
    assert before
    _kill_mid_write([*args, "--gate", "0.99"], tmp_path)  # killed inside the Parquet write
    assert _digest(out) == before
    assert _leftovers(out)
    code, _, err = run(*args, "--gate", "0.99")
    assert code == 0, err
    assert _leftovers(out) == []
    assert len(read_log(out)["nav"]) > 0


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_folder_moved_aside_by_a_dead_run_is_put_back(tmp_path):
    out = tmp_path / "pq"
    lg = make_log(20)
    write_log(lg, out)
    before = _digest(out)
    aside = tmp_path / f".pq.{_host()}-{_dead_pid()}.old"
    os.replace(out, aside)  # as if killed between the two renames of atomic_dir
    clean_stale(out)
    assert _digest(out) == before and not aside.exists()


def test_live_runs_temporaries_are_kept(tmp_path):
    out = tmp_path / "x.mcap"
    live = tmp_path / f".x.mcap.{_host()}-{os.getppid()}.abcd1234.tmp"   # a process that runs
    dead = tmp_path / f".x.mcap.{_host()}-{_dead_pid()}.abcd1234.tmp"
    other_host = tmp_path / f".x.mcap.elsewhere-{_dead_pid()}.abcd1234.tmp"
    for p in (live, dead, other_host):
        p.write_bytes(b"partial")
    with atomic_file(out) as fh:
        fh.write(b"data")
    assert live.exists() and other_host.exists() and not dead.exists()
    assert out.read_bytes() == b"data"


def test_a_dead_runs_temporaries_of_this_process_id_are_removed(tmp_path):
    """A container restarted after a kill runs again as PID 1 on the same host name: what the dead
    run left under this process's id, and this process did not make, is removed (they collected:
    once taken for this live run's), its folder moved aside put back; this run's own are kept."""
    me = f"{_host()}-{os.getpid()}"
    dead_tmp = tmp_path / f".x.mcap.{me}.abcd1234.tmp"
    dead_tmp.write_bytes(b"partial")
    with atomic_file(tmp_path / "x.mcap") as fh:
        fh.write(b"data")
    assert not dead_tmp.exists() and (tmp_path / "x.mcap").read_bytes() == b"data"
    out = tmp_path / "pq"
    write_log(make_log(20), out)
    before = _digest(out)
    os.replace(out, tmp_path / f".pq.{me}.old")   # as if killed between the two renames
    clean_stale(out)
    assert _digest(out) == before and not (tmp_path / f".pq.{me}.old").exists()
    with scratch_dir(out) as scratch, atomic_dir(out) as new:   # this run's scratch beside its output
        (new / "f").write_text("x")
        assert scratch.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pq", "x.mcap"]


def test_failed_write_leaves_previous_version(tmp_path):
    out = tmp_path / "pq"
    write_log(make_log(20), out)
    before = _digest(out)
    with pytest.raises(RuntimeError), atomic_dir(out) as tmp:
        (tmp / "imu.parquet").write_bytes(b"half")
        raise RuntimeError("disk full")
    assert _digest(out) == before and _leftovers(out) == []


def test_stream_names_never_leave_the_output_folder(tmp_path):
    """Stream names come from files (channel metadata, topics, Parquet metadata): sanitized."""
    from gins.io.mcap_log import _stream_name

    assert _stream_name("/x", {"gins.stream": "../../etc/passwd"}, {}) == "etc_passwd"
    assert _stream_name("/../../a b", {}, {}) == "a_b"
    lg = Log()
    with pytest.raises(ValueError):
        lg.add("../x", pd.DataFrame({"t": np.array([T0], np.int64)}))
    # a Parquet file whose metadata names a stream with a path in it
    import pyarrow as pa
    import pyarrow.parquet as pq

    src = tmp_path / "src"
    src.mkdir()
    table = pa.table({"t": np.array([T0, T0 + 1], np.int64), "v": [1.0, 2.0]})
    table = table.replace_schema_metadata({b"gins": b'{"stream": "../../escaped"}'})
    pq.write_table(table, src / "a.parquet")
    out = tmp_path / "deep" / "out"
    write_log(read_log(src), out)
    assert sorted(p.name for p in out.iterdir()) == ["escaped.parquet"]
    assert not list(tmp_path.rglob("escaped*"))[0].relative_to(out).as_posix().startswith("..")


def test_no_unsafe_deserialisation_in_the_io_layer():
    """Nothing read from a file goes through pickle, eval or exec."""
    for f in (ROOT / "gins").rglob("*.py"):
        text = f.read_text()
        for bad in ("pickle", "eval(", "exec(", "allow_pickle=True", "yaml.load(", "marshal"):
            assert bad not in text, f"{f}: {bad}"


@pytest.mark.parametrize("name", ["", ".", ".."])
def test_output_must_name_a_file_or_folder(tmp_path, run, monkeypatch, name):
    sub = tmp_path / "a" / "b"
    sub.mkdir(parents=True)
    (sub / "keep.txt").write_text("mine")
    monkeypatch.chdir(sub)
    code, _, err = run("simulate", "trolley-line", "-o", name, "--duration", "5")
    assert code == 2 and "not a name for an output" in err
    assert (sub / "keep.txt").read_text() == "mine"


def test_existing_folder_with_other_files_is_not_replaced(tmp_path, run):
    out = tmp_path / "docs"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    code, _, err = run("simulate", "trolley-line", "-o", out, "--duration", "5")
    assert code == 2 and "holds more than <stream>.parquet files (thesis.tex)" in err
    assert (out / "thesis.tex").read_text() == "years of work" and len(list(out.iterdir())) == 1


def test_a_link_to_a_folder_replaced_leaves_nothing_beside_it(tmp_path):
    """An output that is a link to a folder: the new folder takes the link's place, the link's
    target is left as it was, and no moved-aside link stays beside it (once, rmtree refused the
    link and ``ignore_errors`` left ``.<name>.<host>-<pid>.old`` there)."""
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "metrics.json").write_text("old")
    (tmp_path / "link").symlink_to("real")
    with atomic_dir(tmp_path / "link") as tmp:
        (tmp / "metrics.json").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    assert not (tmp_path / "link").is_symlink() and (tmp_path / "link" / "metrics.json").read_text() == "new"
    assert (tmp_path / "real" / "metrics.json").read_text() == "old"
