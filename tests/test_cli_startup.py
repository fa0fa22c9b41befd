"""Start-up: ``gins --help`` imports none of the heavy libraries; the lazy registry matches the commands."""

from __future__ import annotations

import json
import subprocess
import sys

import click

HEAVY = ("numba", "scipy", "matplotlib", "ppigrf", "gins.sim", "pandas", "pyarrow")

_PROBE = """
import json, sys
from gins.cli.main import cli
try:
    cli.main(args=sys.argv[1:], prog_name="gins", standalone_mode=False)
except SystemExit:
    pass
print(json.dumps(sorted(sys.modules)))
"""


def _modules_after(*args: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_help_imports_no_heavy_library():
    mods = _modules_after("--help")
    loaded = sorted(m for m in mods if any(m == h or m.startswith(h + ".") for h in HEAVY))
    assert loaded == [], loaded
    assert "gins.cli.info" not in mods   # no command module either


def test_info_help_loads_only_its_command():
    mods = _modules_after("info", "--help")
    assert "gins.cli.info" in mods
    assert not any(m == h or m.startswith(h + ".") for m in mods for h in ("numba", "scipy", "matplotlib", "ppigrf",
                                                                          "gins.sim"))


def test_info_on_an_mcap_log_reads_without_pandas_or_pyarrow():
    """``gins info`` on an MCAP log (numpy columns from the reader): none of the heavy libraries."""
    from pathlib import Path

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "trolley-rect.mcap"
    mods = _modules_after("info", str(log))
    assert "gins.io.mcap_log" in mods   # the log was read
    loaded = sorted(m for m in mods if any(m == h or m.startswith(h + ".") for h in HEAVY))
    assert loaded == [], loaded


def test_registry_matches_the_commands():
    from gins.cli.main import COMMANDS, cli

    ctx = click.Context(cli)
    for name, (_, _, text) in COMMANDS.items():
        cmd = cli.get_command(ctx, name)
        assert cmd is not None and cmd.name == name
        assert cmd.get_short_help_str(limit=10_000) == text, name
    assert cli.get_command(ctx, "nope") is None


def test_unknown_command_is_a_usage_error(run):
    code, _, err = run("nope")
    assert code == 2 and "No such command" in err


def test_every_command_has_examples_in_its_help():
    """``gins COMMAND --help`` shows examples for every command (and every subcommand of a group)."""
    import click

    from gins.cli.main import cli

    ctx = click.Context(cli)
    missing = []
    for name in cli.list_commands(ctx):
        cmd = cli.get_command(ctx, name)
        subs = ([(f"{name} {s}", cmd.get_command(click.Context(cmd), s)) for s in cmd.list_commands(click.Context(cmd))]
                if isinstance(cmd, click.Group) else [(name, cmd)])
        for full, c in subs:
            if "Examples:" not in (c.help or ""):
                missing.append(full)
    assert not missing, f"no examples in the help of: {', '.join(missing)}"


def test_process_on_a_parquet_folder_imports_only_what_it_runs(tmp_path):
    """``gins process`` on an aligned Parquet folder: no simulator, plotting, scipy of gins' own
    (the chi-square gates are ``gins.nav.chi2``'s; numba itself imports scipy.linalg for its BLAS
    check) and no MCAP code."""
    from pathlib import Path

    from gins.align import align
    from gins.io import write_log
    from gins.sim import simulate

    root = Path(__file__).resolve().parents[1]
    lg = simulate("trolley-line", duration=30.0, imu_rate=50.0, aiding_rate=5.0, seed=0)
    lg.streams.pop("truth", None)
    write_log(align(lg).log, tmp_path / "al")
    mods = _modules_after("-q", "process", str(tmp_path / "al"), "-p", str(root / "calibration" / "sim-truth.toml"),
                          "-o", str(tmp_path / "nav"))
    assert (tmp_path / "nav" / "nav.parquet").is_file()
    assert "gins.nav.filters" in mods   # the filter ran in the probe
    unwanted = ("matplotlib", "gins.sim", "gins.report", "gins.align", "scipy.special", "scipy.stats", "scipy.optimize",
                "scipy.signal", "scipy.interpolate", "gins.io.mcap_file", "gins.io.mcap_log", "mcap")
    loaded = sorted(m for m in mods if any(m == h or m.startswith(h + ".") for h in unwanted))
    assert loaded == [], loaded


_LEAVE_PROBE = """
import atexit, sys
from gins.cli import main as m

class Torn:
    def __del__(self):
        print("teardown ran", flush=True)

torn = Torn()
atexit.register(lambda: print("exit handlers ran", flush=True))
sys.argv = ["gins", *sys.argv[1:]]
m.main()
"""


def test_gins_leaves_without_the_interpreters_teardown():
    """``gins`` exits by ``os._exit`` after the exit handlers and a flush: the output and the exit
    code as before, without the teardown (0.3 s of CPU after a ``gins process``)."""
    ok = subprocess.run([sys.executable, "-c", _LEAVE_PROBE, "--version"], capture_output=True, text=True)
    assert ok.returncode == 0
    assert ok.stdout.splitlines() == [f"gins, version {__import__('gins').__version__}", "exit handlers ran"]
    bad = subprocess.run([sys.executable, "-c", _LEAVE_PROBE, "info", "/nonexistent/log"], capture_output=True,
                         text=True)
    assert bad.returncode == 2
    assert bad.stderr.strip().startswith("gins: error: /nonexistent/log")
    assert "teardown ran" not in bad.stdout and "exit handlers ran" in bad.stdout
