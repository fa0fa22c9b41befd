"""The issue's terminal and configuration conventions, point by point: examples in every
``--help`` (the groups' too), shell completion working as the README documents it, and a profile
written by a command carrying its units in comments."""

from __future__ import annotations

import re
from pathlib import Path

import click
from click.testing import CliRunner

from gins.cli.main import cli

ROOT = Path(__file__).resolve().parents[2]


def _all(group, ctx, prefix=("gins",)):
    yield prefix, group
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            yield from _all(cmd, ctx, (*prefix, name))
        else:
            yield (*prefix, name), cmd


def test_every_help_has_examples_groups_too():
    """``gins --help``, ``gins import --help``, ``gins calibrate --help``, ``gins export --help`` (review:
    the groups had none) and every command."""
    cmds = list(_all(cli, click.Context(cli)))
    assert len(cmds) >= 19
    missing = [" ".join(p) for p, c in cmds if "Examples:" not in (c.help or "")]
    assert not missing, missing


def test_shell_completion_as_documented():
    """The README's ``eval "$(_GINS_COMPLETE=bash_source gins)"``: click's script; and completing
    ``gins imp`` offers ``import`` (the lazy group lists its commands without importing them)."""
    readme = (ROOT / "README.md").read_text()
    assert '_GINS_COMPLETE=bash_source gins' in readme
    res = CliRunner().invoke(cli, [], prog_name="gins", env={"_GINS_COMPLETE": "bash_source"})
    assert res.exit_code == 0 and "_gins_completion" in res.output
    res = CliRunner().invoke(cli, [], prog_name="gins",
                             env={"_GINS_COMPLETE": "bash_complete", "COMP_WORDS": "gins imp", "COMP_CWORD": "1"})
    assert res.exit_code == 0 and "plain,import" in res.output


def test_a_profile_written_by_calibrate_carries_its_units(tmp_path, run):
    """gins calibrate mag: every key of the schema it writes has its unit and meaning in the comment line
    above it (the convention for every command that writes a profile: they all write through
    gins.profile.save)."""
    from gins.profile import SCHEMA

    out = tmp_path / "m.toml"
    code, _, err = run("calibrate", "mag", ROOT / "sample_logs" / "mag-tumble.mcap", "-o", out, "--lat", "45.78",
                       "--lon", "126.68", "--date", "2026-06-01")
    assert code == 0, err
    lines = out.read_text().splitlines()
    section, keyed = "", 0
    for i, ln in enumerate(lines):
        if re.fullmatch(r"\[[^\]]+\]", ln.strip()):
            section = ln.strip()[1:-1]
        elif " = " in ln and not ln.startswith(" ") and ln.split(" = ")[0] in SCHEMA.get(section, {}):
            key = ln.split(" = ")[0]
            assert re.match(rf"# {key} \[[^\]]+\]: ", lines[i - 1]), (section, key, lines[i - 1])
            keyed += 1
    assert keyed >= 8   # mount, hard_iron_T, soft_iron, field_norm_T, model, ..., declination_deg
