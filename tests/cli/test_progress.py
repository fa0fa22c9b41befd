"""Progress: a bar with the rate and the time left on a terminal, plain lines otherwise, nothing
with -q; every long step of align, process (forward pass and smoother) and report reports it."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest

from gins.cli import terminal
from gins.cli.terminal import Progress

ROOT = Path(__file__).resolve().parents[2]
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class _Tty(io.StringIO):
    def isatty(self):
        return True


class _Pipe(io.StringIO):
    def isatty(self):
        return False


def test_bar_has_rate_and_time_left(monkeypatch):
    monkeypatch.setenv("COLUMNS", "120")
    tty = _Tty()
    p = Progress(enabled=True, stream=tty)
    p.step("ekf-rk4: forward pass", 100)
    p.fraction(0.25)
    p.fraction(0.5)
    p.done()
    text = ANSI.sub("", tty.getvalue())
    last = [f for f in re.split(r"[\r\n]", text) if f.strip()][-1]
    assert last.startswith("ekf-rk4: forward pass") and "100%" in last, last
    assert re.search(r"[0-9.e+]+ %/s", last) and re.search(r"eta\s+\d+:\d\d:\d\d", last), last
    assert not terminal._LIVE                       # stopped


def test_plain_lines_and_quiet():
    pipe = _Pipe()
    p = Progress(enabled=True, stream=pipe, every_s=0.0)
    p.step("gins report: metrics", 100)
    p.fraction(0.5)
    p.done()
    lines = pipe.getvalue().splitlines()
    assert lines[0].startswith("gins report: metrics: 50% (") and "s left)" in lines[0], lines
    assert "\x1b" not in pipe.getvalue()
    quiet = _Pipe()
    p = Progress(enabled=False, stream=quiet, every_s=0.0)
    p.step("x", 100)
    p.fraction(0.5)
    p.note("a note")
    p.done()
    assert quiet.getvalue() == ""


def test_a_failing_command_stops_its_bar():
    """An error mid-step: run_command stops the bar so the error line is not drawn over."""
    from gins.cli.common import run_command

    @run_command
    def fails():
        Progress(enabled=True, stream=_Tty()).step("a step", 100).fraction(0.3)
        from gins.errors import InputError
        raise InputError("x.mcap: broken")

    with pytest.raises(SystemExit):
        fails()
    assert not terminal._LIVE


@pytest.fixture
def steps(monkeypatch):
    """Every step begun by any Progress, with the fractions its library reported."""
    seen: dict[str, list[float]] = {}
    step, fraction = Progress.step, Progress.fraction

    def rec_step(self, what, total=None, unit="%"):
        seen.setdefault(what, [])
        return step(self, what, total, unit)

    def rec_fraction(self, f):
        seen[self.what].append(float(f))
        return fraction(self, f)

    monkeypatch.setattr(Progress, "step", rec_step)
    monkeypatch.setattr(Progress, "fraction", rec_fraction)
    return seen


def _rises_to_one(fs: list[float], least: int = 2) -> bool:
    rising = all(b >= a for a, b in zip(fs[:-1], fs[1:], strict=True))
    return len(fs) >= least and rising and fs[-1] == pytest.approx(1.0)


def test_align_process_report_report_their_progress(tmp_path, run, steps):
    """Standalone align (review: none), process with the smoother (review: no bar of its own), report
    (review: none; 6.6 s on the Husky bag): each long step gets fractions rising to 1 from its library."""
    log = ROOT / "sample_logs" / "trolley-line.mcap"
    code, _, err = run("align", log, "-o", tmp_path / "al", "--estimate-offsets")
    assert code == 0, err
    assert _rises_to_one(steps["gins align: aligning (estimating the offsets)"])
    code, _, err = run("process", tmp_path / "al", "-p", ROOT / "calibration" / "estimated.toml", "-o",
                       tmp_path / "nav", "--smooth")
    assert code == 0, err
    assert _rises_to_one(steps["ekf-rk4: forward pass"], 1)   # one chunk of 120 s: the forward pass's unit
    assert _rises_to_one(steps["ekf-rk4: smoother"])
    code, _, err = run("report", tmp_path / "nav", "--reference", tmp_path / "al", "-o", tmp_path / "rep")
    assert code == 0, err
    fs = steps["gins report: metrics and figures"]
    assert _rises_to_one(fs) and len(fs) >= 20     # the metrics, each figure, the page
