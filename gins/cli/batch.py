"""``gins batch``: every log under SRC, grouped by glider, through the pipeline into one dataset."""

from __future__ import annotations

import logging
import sys

import click

from gins.cli.common import dumps, run_command

PLAIN_EVERY_S = 2.0


class _Progress:
    """The runner's events (``run_batch(progress=...)``) drawn by ``gins.cli.terminal.Progress``: on
    a terminal a bar over the inputs with the done/failed/skipped counts, the rate and the time
    left (the glider calibrations' bar before it), a failure on a line of its own above; otherwise a
    plain line of counts every few seconds and one per failure; nothing when quiet."""

    def __init__(self, quiet: bool, stream=None):
        from gins.cli.terminal import Progress

        self.bar = Progress(enabled=not quiet, stream=stream, every_s=PLAIN_EVERY_S)
        self.stage = None

    @staticmethod
    def _text(e: dict) -> str:
        return f"{e['done']} done, {e['failed']} failed, {e['skipped']} skipped"

    def __call__(self, e: dict) -> None:
        if e.get("stage") == "calibration":
            self._calibration(e)
            return
        if self.stage != "inputs":
            self.stage = "inputs"
            self.bar.step("gins batch", e["total"], unit="inputs")
        if e["error"]:
            self.bar.note(f"gins batch: {e['input']} failed: {e['error']}")
        self.bar.update(e["done"] + e["failed"] + e["skipped"], total=e["total"], text=self._text(e))

    def _calibration(self, e: dict) -> None:
        """A glider's shared magnetometer calibration done (before its dives are dispatched)."""
        if self.stage != "calibration":
            self.stage = "calibration"
            self.bar.step("gins batch: magnetometer calibrations", e["total"], unit="gliders")
        if e["error"]:
            self.bar.note(f"gins batch: glider {e['glider']}: no shared magnetometer calibration ({e['error']}); "
                          "each dive fits its own")
        self.bar.update(e["done"], total=e["total"])
        if e["done"] == e["total"]:
            self.bar.done(final=True)
            self.stage = None

    def close(self) -> None:
        self.bar.done()


def summary_table(s: dict) -> str:
    """The end-of-run table: a row per glider and the total, then the failures."""
    head = ["glider", "inputs", "done", "skipped", "failed", "dives", "epochs"]
    rows = [[g, v["inputs"], v["done"], v["skipped"], v["failed"], v["dives"], v["epochs"]]
            for g, v in sorted(s["gliders"].items())]
    rows.append(["total", s["inputs"], s["done"], s["skipped"], s["failed"],
                 sum(v["dives"] for v in s["gliders"].values()), sum(v["epochs"] for v in s["gliders"].values())])
    widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
    fmt = lambda r: "  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w)  # noqa: E731
                              for i, (c, w) in enumerate(zip(r, widths, strict=True)))
    lines = [fmt(head), *map(fmt, rows)]
    for f in s["failures"]:
        lines.append(f"failed: {f['input']}: {f['error']}")
    rate = f", {s['dives_per_s']:.2f} dives/s" if s["dives_per_s"] else ""
    lines.append(f"{s['inputs']} input(s) in {s['elapsed_s']:.1f} s ({s['processed']} processed on "
                 f"{s['executor']} x{s['workers']}{rate}) -> {s['out']}")
    shared = {g: c for g, c in s.get("calibrations", {}).items() if c["digest"]}
    if shared:
        named = [f"{g} (from {len(c['dives'])} dives)" for g, c in shared.items()]
        lines.append(f"magnetometer calibrated once per glider ({len(named)}): " + ", ".join(named[:5])
                     + (", ..." if len(named) > 5 else ""))
    if s["removed"]:
        lines.append(f"removed from the dataset (no longer under SRC): {', '.join(s['removed'])}")
    if s["report"]:
        lines.append(f"report: {s['report']}")
    return "\n".join(lines)


@click.command()
@click.argument("src", type=click.Path())
@click.option("-p", "--profile", "profile_path", required=True, type=click.Path(), help="Calibration profile (TOML).")
@click.option("-o", "--output", required=True, type=click.Path(),
              help="Output folder: manifest.parquet, nav/glider=<id>/dive=<n>/nav.parquet, "
                   "dives/glider=<id>/dives.parquet, report/.")
@click.option("-j", "--jobs", type=click.IntRange(1, 256), default=None,
              help="Local worker processes (default: the core count; 1: in this process).")
@click.option("--dask", "dask", metavar="ADDRESS",
              help="Run on a Dask cluster instead: a scheduler (tcp://host:8786) or local:N (a LocalCluster "
                   "of N worker processes).")
@click.option("--filters", default="ekf-rk4", show_default=True,
              help="Comma-separated filters for logs with an IMU (ekf-rk4, ekf, kf-rk4, dr); a log without "
                   "one gets dr.")
@click.option("--surface-drift", type=click.Choice(["model", "none"]), default="model", show_default=True,
              help="dr filter: model the drift at the surface, or none (the Seaglider basestation's convention).")
@click.option("--speed-source", type=click.Choice(["hdm", "gsm", "model"]), default="hdm", show_default=True,
              help="Seaglider dives: the basestation's hydrodynamic-model speed, its glide-slope speed, or ours.")
@click.option("--glider-from", "glider_from", metavar="KEY",
              help="Name each log's glider by this metadata key instead of its first folder under SRC.")
@click.option("--retry-failed", is_flag=True, help="Run again the inputs that failed (unchanged ones are "
                                                   "otherwise left failed).")
@click.option("--report/--no-report", default=True, show_default=True,
              help="Write OUT/report/ (report.html, report.json: a row per glider).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@run_command
def batch(src, profile_path, output, jobs, dask, filters, surface_drift, speed_source, glider_from, retry_failed,
          report, as_json) -> None:
    """Every log under SRC (MCAP, Parquet folders, Seaglider p*.nc, Slocum *.dbd), grouped by glider,
    through the pipeline into one dataset, resumable.

    SRC is a folder or an fsspec URL (s3://bucket/fleet, memory://..., file://...;
    each worker fetches its own input). OUT is a folder (or a file:// URL). The
    glider is the first folder level under SRC (or --glider-from a metadata
    key). A glider's Seaglider dives share one magnetometer calibration, fitted
    once on up to 10 of them as gins pipeline fits a mission's. A log with an
    IMU is aligned and run through the INS filters with the smoother
    (--filters); one without (a Seaglider dive, a Slocum segment) is
    dead-reckoned (dr). OUT/manifest.parquet holds a row per input (its
    SHA-256, status, error, durations, outputs, the profile's hash, the gins
    version); a second run skips what is done with the same input, profile,
    settings and version, re-runs what changed, and --retry-failed what failed.
    One bad input fails alone. Exit status 1 when an input failed.

    \b
    Examples:
      gins batch fleet/ -p glider.toml -o out-fleet/ -j 2
      gins batch fleet/ -p glider.toml -o out-fleet/ --dask tcp://scheduler:8786
      gins batch fleet/ -p glider.toml -o out-fleet/ --dask local:4 --json
      gins batch s3://centre/fleet -p glider.toml -o /shared/out-fleet --dask tcp://scheduler:8786
    """
    from gins.batch import Settings, run_batch

    if jobs is not None and dask:
        raise click.BadParameter("give -j or --dask, not both", param_hint="--dask")
    names = tuple(f.strip() for f in filters.split(",") if f.strip())
    from gins.batch.worker import FILTERS

    bad = [f for f in names if f not in FILTERS]
    if bad or not names:
        raise click.BadParameter(f"unknown filter(s) {', '.join(bad) or '(none)'}; choose from "
                                 f"{', '.join(FILTERS)}", param_hint="--filters")
    quiet = logging.getLogger("gins").level >= logging.ERROR
    progress = _Progress(quiet)
    settings = Settings(filters=names, surface_drift=surface_drift, speed_source=speed_source,
                        glider_from=glider_from)
    try:
        res = run_batch(src, profile_path, output, settings, jobs=jobs, dask=dask, retry_failed=retry_failed,
                        report=report, progress=progress)
    finally:
        progress.close()
    s = res.summary()
    click.echo(dumps(s) if as_json else summary_table(s))
    if s["failed"]:
        sys.exit(1)
