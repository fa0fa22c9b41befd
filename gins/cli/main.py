"""``gins``: the click group and its global options."""

from __future__ import annotations

import logging

import click

from gins import __version__


class _Formatter(logging.Formatter):
    def format(self, record):
        return f"gins: {record.levelname.lower()}: {record.getMessage()}"


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="gins")
@click.option("-v", "--verbose", count=True, help="More logging on stderr (-vv for debug).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors on stderr.")
def cli(verbose: int, quiet: bool) -> None:
    """Post-processing of underwater-glider navigation logs (INS/DR, EKF/RK4).

    Results go to stdout, messages to stderr. Logs are MCAP files (ROS 2, CDR)
    or Parquet folders; see each command's --help.
    """
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    handler = logging.StreamHandler()
    handler.setFormatter(_Formatter())
    root = logging.getLogger("gins")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def _register() -> None:
    from gins.cli import align, calibrate, convert, importers, info, process, report, simulate

    cli.add_command(info.info)
    cli.add_command(convert.convert)
    cli.add_command(simulate.simulate)
    cli.add_command(calibrate.calibrate)
    cli.add_command(importers.import_group)
    cli.add_command(align.align)
    cli.add_command(process.process)
    cli.add_command(report.report)
    cli.add_command(report.pipeline)


_register()


def main() -> None:
    cli()


if __name__ == "__main__":
    main()
