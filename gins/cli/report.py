"""``gins report`` and ``gins pipeline``: the paper's tables and figures, and the one-command main job."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import click

from gins.cli.common import dumps, parse_topics, run_command, topic_option
from gins.cli.process import filter_options
from gins.errors import InputError

log = logging.getLogger(__name__)


def _show(m: dict) -> None:
    from gins.report.render import ROWS, TRUTH_ROWS, terminal_table

    styled = sys.stdout.isatty()
    for rows, title in ((ROWS, "Accuracy against the references (as the paper's Tables 3-4)"),
                        (TRUTH_ROWS, "Accuracy against the simulator's truth"),
                        ("dives", "Dives: depth-averaged current (+-1 sigma)")):
        t = terminal_table(m, title, rows, styled)
        if t:
            click.echo(t)


@click.command()
@click.argument("navs", metavar="NAV...", nargs=-1, required=True, type=click.Path())
@click.option("--reference", "reference", required=True, type=click.Path(),
              help="Log with the references: ahrs, gps (and truth for simulated logs).")
@click.option("-o", "--output", type=click.Path(), help="Folder for metrics.json, the figures and report.html.")
@click.option("--json", "as_json", is_flag=True, help="Print metrics.json on stdout instead of the table.")
@topic_option
@run_command
def report(navs, reference, output, as_json, topics) -> None:
    """Accuracy of navigation solutions (nav.parquet files or folders, one per filter) against the
    AHRS, GPS and, for simulated logs, the truth: RMSE, mean, std, max, 95th percentile; NIS/NEES.

    \b
    Examples:
      gins report out/nav/ekf-rk4 out/nav/ekf --reference out/aligned -o report/
      gins report nav/ --reference log.mcap --json
    """
    from gins.cli.terminal import Progress
    from gins.io import read_log
    from gins.io.atomic import check_not_input
    from gins.report.build import build_report, load_solution

    if output:
        check_not_input(output, [*navs, reference])
    pr = Progress()
    pr.step(f"gins report: reading {len(navs)} solution(s) and {reference}")
    sols = {}
    for p in navs:
        name, df = load_solution(p)
        if name in sols:  # the same filter twice (e.g. two profiles): name them by their folders
            name = Path(p).name if Path(p).is_dir() else Path(p).parent.name
        while name in sols:
            name = f"{name}-{len(sols)}"
        sols[name] = df
    with pr:
        ref = read_log(reference, parse_topics(topics))
        pr.step("gins report: metrics" + (" and figures" if output else ""), 100)
        m = build_report(sols, ref, output, progress=pr.fraction)
        pr.done()
    m.pop("_figures", None)
    if as_json:
        click.echo(dumps(m))
    else:
        _show(m)
        if output:
            click.echo(f"report: {Path(output) / 'report.html'}")


def _default(path: str, what: str) -> str:
    p = Path(path)
    if p.exists():
        return str(p)
    import gins

    alt = Path(gins.__file__).resolve().parents[1] / path
    if alt.exists():
        return str(alt)
    raise InputError(f"{path}: no such file (no {what} given, and the bundled one is not here): run from the "
                     f"gins checkout or pass LOG and -p PROFILE")


@click.command()
@click.argument("log_paths", metavar="[LOG...]", nargs=-1, type=click.Path())
@click.option("-p", "--profile", "profile_path", type=click.Path(),
              help="Calibration profile (default: calibration/estimated.toml).")
@click.option("-o", "--output", default="out", show_default=True, type=click.Path(), help="Output folder.")
@click.option("--filters", default=None,
              help="Comma-separated filters (default: ekf-rk4,ekf,kf-rk4 for a log with an IMU, dr without).")
@click.option("--estimate-offsets/--no-estimate-offsets", default=True, show_default=True)
@click.option("--smooth/--no-smooth", default=True, show_default=True,
              help="RTS smoother (nav.parquet smoothed, forward.parquet the filter's).")
@filter_options
@click.option("--speed-source", type=click.Choice(["hdm", "gsm", "model"]), default="hdm", show_default=True,
              help="Seaglider dives: the basestation's hydrodynamic-model speed (hdm), its glide-slope speed "
                   "(gsm), or our own flight model (model).")
@click.option("--init-lat", type=float,
              help="Initial latitude [deg] (default: the first GPS fix, else the log's home position).")
@click.option("--init-lon", type=float, help="Initial longitude [deg].")
@click.option("--init-heading", type=float,
              help="Initial true heading [deg] (default: from the magnetometer, else the ahrs stream's heading).")
@click.option("-j", "--jobs", type=click.IntRange(1, 256), default=None,
              help="Missions: dives processed in parallel (default: the core count).")
@click.option("--force", is_flag=True, help="Missions: re-process dives already done.")
@click.option("--json", "as_json", is_flag=True, help="Print metrics.json on stdout instead of the tables.")
@topic_option
@click.pass_context
@run_command
def pipeline(ctx, log_paths, profile_path, output, filters, estimate_offsets, smooth, gps, holdout, surface_drift,
             heading_aiding, declination, speed_source, init_lat, init_lon, init_heading, jobs, force, as_json,
             topics) -> None:
    """Align, process with all three filters, report: the main job, in one command.

    Without arguments: the bundled sample_logs/trolley-rect.mcap with
    calibration/estimated.toml, into out/ (aligned/, nav/<filter>/nav.parquet,
    report/report.html, report/metrics.json, report/*.png). A glider dive gets
    its surface fixes as measurements, the ocean current, the smoother and a
    per-dive table (nav/<filter>/dives.parquet).

    \b
    Examples:
      gins pipeline
      gins pipeline sample_logs/glider-sawtooth.mcap -o out-glider
      gins pipeline dive.mcap -p glider.toml --holdout-gps 1200:1500 --filters ekf-rk4
    """
    from gins import profile
    from gins.align import align
    from gins.cli.process import check_profile, run_filters
    from gins.cli.terminal import Progress
    from gins.io import read_log, write_log
    from gins.io.atomic import check_not_input
    from gins.nav.filters import Options
    from gins.report.build import build_report, load_solution

    profile_path = profile_path or _default("calibration/estimated.toml", "profile")
    log_paths = list(log_paths) or [_default("sample_logs/trolley-rect.mcap", "LOG")]
    check_not_input(output, [*log_paths, profile_path])
    pr = Progress()
    out = Path(output)
    prof = profile.load(profile_path)
    if _is_mission(log_paths):
        _mission(log_paths, prof, out, smooth, holdout, surface_drift, declination, speed_source, jobs, force,
                 as_json)
        return
    log_path = log_paths[0]
    pr.step(f"[1/3] reading {log_path}")
    lg = read_log(log_path, parse_topics(topics))
    names = _filter_names(filters, lg)
    check_profile(prof, profile_path, names)   # refused before OUT/aligned is written
    if any(f != "dr" for f in names):
        from gins.nav.heading_aiding import choose

        choose(lg, heading_aiding)
    pr.step(f"[1/3] aligning {log_path}", 100)
    res = align(lg, estimate=estimate_offsets, progress=pr.fraction)
    write_log(res.log, out / "aligned", inputs=[log_path])
    pr.done()
    opts = Options(smooth=smooth, gps=gps, holdout=holdout, declination_deg=declination,
                   init_lat=init_lat, init_lon=init_lon, init_heading=init_heading, heading_aiding=heading_aiding)
    summary = run_filters(res.log, prof, names, opts, str(out / "nav"), None, [log_path, profile_path], always_sub=True,
                surface_drift=surface_drift, progress=pr)
    pr.step("[3/3] reporting", 100)
    sols = dict(load_solution(str(out / "nav" / f)) for f in names)
    m = build_report(sols, res.log, str(out / "report"), title=f"gins pipeline: {Path(log_path).name}",
                     progress=pr.fraction)
    pr.done()
    m.pop("_figures", None)
    if as_json:
        click.echo(dumps(m))
        return
    from gins.nav.heading_aiding import describe

    for f, s in summary.items():
        if s.get("heading_aiding"):
            click.echo(f"{f}: {describe(s['heading_aiding'], s['declination_deg'])}")
    _show(m)
    click.echo(f"report: {out / 'report' / 'report.html'}")


def _filter_names(filters: str | None, lg) -> list[str]:
    """``--filters`` as a list of names; by default the three INS filters for a log with an IMU,
    else the dead reckoning."""
    from gins.cli.process import default_filter

    if filters is None:
        return ["ekf-rk4", "ekf", "kf-rk4"] if "imu" in lg else [default_filter(lg)]
    names = [f.strip() for f in filters.split(",") if f.strip()]
    bad = [f for f in names if f not in ("ekf-rk4", "ekf", "kf-rk4", "dr")]
    if bad or not names:
        raise click.BadParameter(f"unknown filter(s) {', '.join(bad) or '(none)'}", param_hint="--filters")
    return names


VENDOR_SUFFIXES = (".nc", ".dbd", ".sbd", ".ebd", ".tbd")


def _is_mission(paths) -> bool:
    """Several logs, vendor files (Seaglider .nc, Slocum .dbd) or a folder of them: a mission."""
    if len(paths) > 1:
        return True
    p = Path(paths[0])
    if p.suffix.lower() in VENDOR_SUFFIXES:
        return True
    return p.is_dir() and any(any(p.glob(g)) for g in ("p*.nc", "*.dbd", "*.sbd"))


def _mission(paths, prof, out: Path, smooth, holdout, surface_drift, declination, speed_source, jobs, force,
             as_json: bool) -> None:
    """Dead-reckon a mission's dives in parallel, merge them, and write the mission report."""
    from gins.cli.terminal import Progress
    from gins.nav.dead_reckoning import DrOptions
    from gins.nav.mission import run_mission
    from gins.report.mission import mission_report

    opts = DrOptions(surface_drift=surface_drift, holdout=holdout, declination_deg=declination,
                     smooth=smooth)
    pr = Progress()
    failed = []

    def progress(i, n, name, error):
        if i == 1 or pr.what == "":
            pr.step("gins pipeline: dives", n, unit="dives")
        if error:
            failed.append(name)
        pr.advance()

    log.warning("a mission of vendor files (no IMU): the dead-reckoning filter (dr), dive by dive")
    with pr:
        res = run_mission(paths, prof, opts, str(out), jobs=jobs, force=force, speed_source=speed_source,
                          progress=progress)
        pr.done()
    for w in res.warnings:
        log.warning("%s", w)
    # each failed dive is an error when others were processed (exit 1); when none was, a warning
    # before the one error line that says so (exit 2)
    say = log.error if len(res.nav) else log.warning
    for name, err in res.failed.items():
        say("%s failed: %s", name, err)
    if not len(res.nav):
        where = paths[0] if len(paths) == 1 else f"{paths[0]} (and {len(paths) - 1} more)"
        raise InputError(f"{where}: no dive of the mission could be processed")
    m = mission_report(res, str(out / "report"))
    if as_json:
        m.pop("table", None)
        click.echo(dumps(m))
    else:
        click.echo(f"{len(res.done)} dive(s) processed, {len(res.skipped)} already done, {len(res.failed)} failed "
                   f"-> {out / 'nav' / 'dr'}")
        click.echo(m["table"])
        click.echo(f"report: {out / 'report' / 'report.html'}")
    if res.failed:
        raise SystemExit(1)
