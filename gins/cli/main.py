"""``gins``: the click group and its global options.

The group is lazy: it knows each command's name, module and one-line help, and
imports a command's module only when that command runs (or its own --help is
asked for), so ``gins --help`` and light commands do not pay for numba, scipy,
matplotlib, ppigrf or the simulator.
"""

from __future__ import annotations

import importlib
import logging
import os

import click

# numpy advises huge pages for large arrays; where the kernel's THP defrag is "madvise" (a usual
# default) their first touch may make it compact memory: 5.9 s of system time of calibrate allan on
# 12 h here, 0.9 s without. gins streams through its arrays, where huge pages gain little; set
# NUMPY_MADVISE_HUGEPAGE=1 to have them. Before numpy is imported (the commands import it).
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

from gins import __version__

# name -> (module, attribute, one-line help); tests/test_cli_startup.py keeps the help
# lines equal to the commands' own
COMMANDS: dict[str, tuple[str, str, str]] = {
    "info": ("gins.cli.info", "info",
             "Streams of a log (MCAP file or Parquet folder): type, count, span, rate, jitter, gaps."),
    "convert": ("gins.cli.convert", "convert",
                "Convert a log between MCAP and a Parquet folder (one <stream>.parquet per stream)."),
    "simulate": ("gins.cli.simulate", "simulate", "Simulate SCENARIO into a log with ground truth."),
    "calibrate": ("gins.cli.calibrate", "calibrate",
                  "Calibrate sensors from bench logs; results go into a profile TOML."),
    "import": ("gins.cli.importers", "import_group",
               "Import vendors' logs (Seaglider, Slocum, PX4 ULog, ROS bags) as gins logs."),
    "align": ("gins.cli.align", "align", "Put every stream of LOG... on the reference stream's clock."),
    "process": ("gins.cli.process", "process",
                "Run the INS/DR filter on ALIGNED (the output of gins align, or any log)."),
    "report": ("gins.cli.report", "report",
               "Accuracy of navigation solutions (nav.parquet files or folders, one per filter) against the "
               "AHRS, GPS and, for simulated logs, the truth: RMSE, mean, std, max, 95th percentile; NIS/NEES."),
    "pipeline": ("gins.cli.report", "pipeline",
                 "Align, process with all three filters, report: the main job, in one command."),
    "export": ("gins.cli.export", "export",
               "Export a mission's navigation solution to community formats: OceanGliders OG1 netCDF."),
    "batch": ("gins.cli.batch", "batch",
              "Every log under SRC (MCAP, Parquet folders, Seaglider p*.nc, Slocum *.dbd), grouped by glider, "
              "through the pipeline into one dataset, resumable."),
}


class _Formatter(logging.Formatter):
    def format(self, record):
        return f"gins: {record.levelname.lower()}: {record.getMessage()}"


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*COMMANDS, *self.commands})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        if cmd_name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[cmd_name]
        cmd = getattr(importlib.import_module(module), attr)
        self.add_command(cmd, cmd_name)
        return cmd

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The command list from the registry's help lines (nothing imported)."""
        rows = []
        limit = formatter.width - 6 - max(len(n) for n in COMMANDS)
        for name in self.list_commands(ctx):
            if name in COMMANDS:
                text = COMMANDS[name][2]
                rows.append((name, click.utils.make_default_short_help(text, limit)))
            else:
                rows.append((name, self.commands[name].get_short_help_str(limit)))
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="gins")
@click.option("-v", "--verbose", count=True, help="More logging on stderr (-vv for debug).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors on stderr.")
def cli(verbose: int, quiet: bool) -> None:
    """Post-processing of underwater-glider navigation logs (INS/DR, EKF/RK4).

    Results go to stdout, messages to stderr. Logs are MCAP files (ROS 2, CDR)
    or Parquet folders; see each command's --help. Shell completion:
    eval "$(_GINS_COMPLETE=bash_source gins)" (zsh_source, fish_source).

    \b
    Examples:
      gins pipeline
      gins simulate trolley-rect -o t.mcap && gins info t.mcap
      gins -q process aligned/ -p calibration/estimated.toml -o nav/ --json
    """
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    handler = logging.StreamHandler()
    handler.setFormatter(_Formatter())
    root = logging.getLogger("gins")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def main() -> None:
    """The ``gins`` command: the group, then a quick exit (``leave``)."""
    try:
        cli.main(prog_name="gins")
    except SystemExit as exc:
        leave(exc.code)
    leave(0)


def leave(code) -> None:
    """Exit with ``code`` (``SystemExit``'s meaning: None is 0, a string is said on stderr and is 1)
    without the interpreter's teardown, which frees numba's, LLVM's and pandas' objects one by one
    after the command's work is done (0.25-0.35 s of CPU after a ``gins process``, measured): the
    exit handlers run, the streams are flushed, then ``os._exit``. With a thread still running
    (none of gins' own outlives its command) the usual ``sys.exit``."""
    import atexit
    import sys
    import threading

    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        sys.exit(code)
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    atexit._run_exitfuncs()
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a closed pipe: nothing more can be said there
            pass
    os._exit(code or 0)


if __name__ == "__main__":
    main()
