"""``--json`` on every command that reports: one JSON object on stdout, the same facts as the text.
Progress and tables: plain text when not a terminal (as here), nothing on stderr with -q."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "calibration" / "sim-truth.toml"


def _json(run, *args) -> dict:
    code, out, err = run(*args, "--json")
    assert code == 0, err
    return json.loads(out)


def test_every_reporting_command_speaks_json(run, tmp_path):
    sim = _json(run, "simulate", "trolley-line", "-o", tmp_path / "t.mcap", "--duration", "60")
    assert sim["scenario"] == "trolley-line" and sim["duration_s"] == 60.0
    assert sim["streams"]["imu"] == 61 and sim["samples"] == sum(sim["streams"].values())
    conv = _json(run, "convert", tmp_path / "t.mcap", tmp_path / "t")
    assert conv["streams"] == sim["streams"]
    assert len(pd.read_parquet(tmp_path / "t" / "imu.parquet")) == conv["streams"]["imu"]
    info = _json(run, "info", tmp_path / "t")
    assert info["streams"]["imu"]["count"] == 61
    al = _json(run, "align", tmp_path / "t", "-o", tmp_path / "al")
    assert isinstance(al, dict) and al
    pr = _json(run, "process", tmp_path / "al", "-p", PROFILE, "-o", tmp_path / "nav")
    assert pr["ekf-rk4"]["epochs"] == len(pd.read_parquet(tmp_path / "nav" / "nav.parquet"))
    pl = _json(run, "pipeline", tmp_path / "t.mcap", "-p", PROFILE, "-o", tmp_path / "pl", "--filters", "ekf-rk4")
    on_disk = json.loads((tmp_path / "pl" / "report" / "metrics.json").read_text())
    assert pl["filters"]["ekf-rk4"]["vs_gps"] == on_disk["filters"]["ekf-rk4"]["vs_gps"]


def test_tables_are_plain_text_off_a_terminal(run, tmp_path):
    code, out, err = run("-q", "pipeline", ROOT / "sample_logs" / "trolley-rect.mcap", "-p", PROFILE,
                         "-o", tmp_path / "pl", "--filters", "ekf-rk4")
    assert code == 0, err
    assert err == ""                                   # -q: no progress, no warnings
    assert out.isascii() and "\x1b[" not in out        # no box characters or colours in a pipe
    assert "| Heading (deg) |" in out


def _commands(group, ctx, prefix=()):
    import click

    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, ctx, (*prefix, name))
        else:
            yield (*prefix, name), cmd


def test_every_command_has_json_and_examples():
    """Walk the command tree: every command takes --json and its help ends with examples."""
    import click

    from gins.cli.main import cli

    cmds = list(_commands(cli, click.Context(cli)))
    assert len(cmds) >= 15
    for path, cmd in cmds:
        opts = {o for p in cmd.params for o in getattr(p, "opts", [])}
        assert "--json" in opts, " ".join(path)
        assert "Examples:" in (cmd.help or ""), " ".join(path)
