"""A report folder appears whole or not at all: written beside its place and renamed into it; an
existing file or a folder holding more than a report is not replaced (once: the figures were
written one by one into the folder, and an existing file as -o was an internal error, exit 70)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from click.testing import CliRunner

from gins.cli.main import cli
from gins.io import read_log, write_log
from gins.report import render
from gins.report.build import build_report, load_solution
from gins.sim import simulate

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    d = tmp_path_factory.mktemp("rep")
    write_log(simulate("trolley-line", duration=120, seed=12), d / "log.mcap")
    res = CliRunner().invoke(cli, ["process", str(d / "log.mcap"), "-p", str(ROOT / "calibration" / "sim-truth.toml"),
                                   "-o", str(d / "nav"), "--filter", "ekf"], catch_exceptions=False)
    assert res.exit_code == 0, res.stderr
    return d


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_an_existing_file_as_the_report_folder_is_refused(solved, tmp_path, run):
    f = tmp_path / "notes.toml"
    f.write_text("keep me")
    code, _, err = run("report", solved / "nav", "--reference", solved / "log.mcap", "-o", f)
    assert code == 2, err
    assert err.strip() == f"gins: error: output {f} exists and is not a folder"
    assert f.read_text() == "keep me"


def test_a_folder_holding_more_than_a_report_is_not_replaced(solved, tmp_path, run):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("keep me")
    code, _, err = run("report", solved / "nav", "--reference", solved / "log.mcap", "-o", d)
    assert code == 2, err
    assert err.startswith(f"gins: error: {d}: the folder exists and holds more than a report (thesis.tex)")
    assert sorted(p.name for p in d.iterdir()) == ["thesis.tex"]


def test_a_report_failing_mid_write_leaves_the_previous_one(solved, tmp_path, run, monkeypatch):
    out = tmp_path / "rep"
    code, _, err = run("report", solved / "nav", "--reference", solved / "log.mcap", "-o", out)
    assert code == 0, err
    before = _digest(out)
    assert "report.html" in before and "metrics.json" in before and any(n.endswith(".png") for n in before)
    code, _, err = run("report", solved / "nav", "--reference", solved / "log.mcap", "-o", out)   # replaced
    assert code == 0, err
    assert sorted(_digest(out)) == sorted(before)
    before = _digest(out)

    def boom(*a, **k):
        raise RuntimeError("killed")

    monkeypatch.setattr(render, "html_report", boom)   # after the figures and metrics.json are written
    name, nav = load_solution(str(solved / "nav"))
    nav["heading"] = (nav["heading"] + 5.0) % 360.0   # another solution: other metrics, other figures
    with pytest.raises(RuntimeError):
        build_report({name: nav}, read_log(solved / "log.mcap"), str(out))
    assert _digest(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]   # no temporary left beside it
