"""``gins process``: the INS/DR integrated navigation filter (EKF/RK4, EKF, KF/RK4)."""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import replace
from pathlib import Path

import click

from gins.cli.common import dumps, parse_topics, run_command, topic_option

log = logging.getLogger(__name__)


VENDOR_SUFFIXES = (".nc", ".dbd", ".sbd")   # a Seaglider or Slocum file, imported on the fly


def load_aligned(path: str, topics=None):
    """A log ready for the filter: aligned by ``gins align``, or aligned with its defaults now."""
    from gins.align import align
    from gins.io import read_log

    if Path(path).suffix.lower() in VENDOR_SUFFIXES:  # a vendor's file: imported on the fly
        from gins.nav.mission import read_unit, units_of

        lg = read_unit(units_of([path])[0])
    else:
        lg = read_log(path, topics)
    if "align" not in lg.meta:
        log.info("%s is not aligned yet: aligning with the defaults (sort, drop duplicates)", path)
        lg = align(lg).log
    return lg


def run_dead_reckoning(lg, prof, opts, surface_drift: str = "model"):
    """The dr filter with the options it shares with the INS filters."""
    from gins.nav.dead_reckoning import DrOptions, run_dr

    return run_dr(lg, prof, DrOptions(surface_drift=surface_drift, holdout=opts.holdout, gps=opts.gps,
                                      declination_deg=opts.declination_deg, init_lat=opts.init_lat,
                                      init_lon=opts.init_lon, heading_std_deg=opts.heading_std_deg,
                                      speed_std=opts.speed_std, gate_probability=opts.gate_probability,
                                      recover_after=opts.recover_after, smooth=opts.smooth))


def open_aligned(path: str, topics, scratch):
    """The filter's input (``gins.nav.inputs.FilterInput``): an aligned Parquet folder read a batch
    of rows at a time, an aligned MCAP file a chunk at a time (the IMU and magnetometer into
    ``scratch``'s tables: bounded memory); anything else (a log not aligned yet, an MCAP file whose
    summary cannot be read, a damaged one whose messages come out of order) read once, and
    aligned, in memory: its warnings said once."""
    from gins.io import detect_format
    from gins.io.parquet import stream_readers
    from gins.nav import inputs

    fmt = None if Path(path).suffix.lower() in VENDOR_SUFFIXES else detect_format(path)
    if fmt == "parquet" and Path(path).is_dir():
        _, meta, _ = stream_readers(path)
        if "align" in meta:
            return inputs.from_parquet(path, scratch)
    elif fmt == "mcap":
        from gins.io.mcap_log import mcap_metadata

        meta = mcap_metadata(path)   # None: no summary (a damaged file): read whole, once, below
        if meta is not None and "align" in meta.get("gins", {}):
            inp = inputs.from_mcap(path, scratch, topics)
            if inp is not None:   # None: messages came late (warned of by the read whole below)
                return inp
    return inputs.from_log(load_aligned(path, topics))


def run_filters(lg, prof, filters, opts, out_dir: str, mcap: str | None, inputs, always_sub: bool = False,
                scratch: str | None = None, surface_drift: str = "model", progress=None) -> dict:
    """Run each filter, write OUT[/filter]/nav.parquet (and the MCAP views); return a summary.

    ``lg`` is a log in memory or a ``FilterInput`` (see ``open_aligned``); ``progress`` a
    ``gins.cli.terminal.Progress`` (a bar per INS filter's forward pass and one for its smoother), or
    None. The INS filters write their solution as it is made, in row groups, and the smoother's
    records go to scratch files in ``scratch`` (by default a folder beside the output); ``dr`` (a
    log without an IMU is small) runs on a log in memory."""
    from gins.io.atomic import scratch_dir
    from gins.nav import inputs as nav_inputs

    if scratch is None:
        with scratch_dir(out_dir) as tmp:
            return run_filters(lg, prof, filters, opts, out_dir, mcap, inputs, always_sub, str(tmp), surface_drift,
                               progress)
    from gins import kernels
    from gins.nav import engine

    ins = [f for f in filters if f != "dr"]
    inp = None
    if ins:
        inp = lg if isinstance(lg, nav_inputs.FilterInput) else nav_inputs.from_log(lg)
    # the INS filters decide together whether their kernels run as Python (a small log, the compile
    # cache cold) or compiled: gins.kernels; the dead reckoning decides for itself (run_dr)
    decide = kernels.kernels_for(inp.imu.n * len(ins), engine.run_chunk) if ins else contextlib.nullcontext()
    with decide:
        return _run_each(lg, prof, filters, opts, out_dir, mcap, inputs, always_sub, scratch, surface_drift,
                         progress, inp)


def _run_each(lg, prof, filters, opts, out_dir: str, mcap: str | None, inputs, always_sub: bool, scratch: str,
              surface_drift: str, progress, inp) -> dict:
    """``run_filters``' loop over the filters."""
    from gins.nav import inputs as nav_inputs

    summary = {}
    for f in filters:
        t0 = time.perf_counter()
        sub = Path(out_dir) / f if (len(filters) > 1 or always_sub) else Path(out_dir)
        if f == "dr":
            if isinstance(lg, nav_inputs.FilterInput):
                raise ValueError("the dr filter runs on a log in memory, not a FilterInput")
            res = _write_dr(lg, prof, opts, surface_drift, sub, inputs)
        else:
            fwd = smo = None
            if progress is not None:
                progress.step(f"{f}: forward pass", 100)
                fwd = progress.fraction
                smo = _smoother_bar(progress, f)
            res = _write_ins(inp, prof, f, opts, sub, inputs, Path(scratch) / f, fwd, smo)
            if progress is not None:
                progress.done()
        for w in res.warnings:
            log.warning("%s: %s", f, w)
        if mcap:
            _write_mcap_views(mcap, f, len(filters), sub, res.meta, inputs)
        summary[f] = _summary(res, sub, time.perf_counter() - t0)
    return summary


def _write_dr(lg, prof, opts, surface_drift: str, sub: Path, inputs):
    """The dr filter on ``lg``; its solution, dives and fixes written to ``sub``."""
    from gins.io import write_log
    from gins.nav.output import solution_log

    res = run_dead_reckoning(lg, prof, opts, surface_drift)
    write_log(solution_log(res.nav, res.meta, forward=res.forward, dives=res.dives, fixes=res.fixes), sub,
              inputs=inputs)
    res.rows, res.last = len(res.nav), res.nav.iloc[-1]
    return res


def _smoother_bar(progress, f: str):
    """The smoother's progress callback: its own bar, begun when the smoother begins."""
    def report(fraction: float) -> None:
        if progress.what != f"{f}: smoother":
            progress.step(f"{f}: smoother", 100)
        progress.fraction(fraction)
    return report


def _write_ins(inp, prof, f: str, opts, sub: Path, inputs, scratch: Path, progress=None, smoother_progress=None):
    """An INS filter over ``inp``, its solution written to ``sub`` in row groups as it is made."""
    from gins.io import parquet_output
    from gins.io.spill import Scratch
    from gins.nav.filters import run
    from gins.nav.output import ParquetSink

    sources = [s for s in (inp.view.source or "").split(",") if s]
    with parquet_output(sub, [*inputs, *sources]) as folder, Scratch(scratch) as tables:
        sink = ParquetSink(folder)
        try:
            return run(inp, prof, f, opts, sink, tables, progress=progress, smoother_progress=smoother_progress)
        finally:
            sink.close()


def _write_mcap_views(mcap: str, f: str, n_filters: int, sub: Path, meta: dict, inputs) -> None:
    """The solution as MCAP (/nav, /nav/fix, /nav/odom): one file per filter when there are several."""
    from gins.io import read_log, write_log
    from gins.nav.output import solution_log

    m = mcap if n_filters == 1 else str(Path(mcap).with_suffix("")) + f"-{f}.mcap"
    nav = read_log(sub / "nav.parquet", warn=False)["nav"]   # the views need the whole solution
    write_log(solution_log(nav, meta, ros_views=True), m, inputs=inputs)


def _summary(res, sub: Path, seconds: float) -> dict:
    last = res.last
    return {"output": str(sub / "nav.parquet"), "epochs": res.rows, "counts": res.counts,
            "warnings": res.warnings, "seconds": seconds,
            "final_std": {k: float(last[k]) for k in ("lat_std", "lon_std", "heading_std")},
            "heading_source": res.meta.get("heading_source"), "speed_source": res.meta.get("speed_source"),
            "heading_aiding": res.meta.get("heading_aiding"), "declination_deg": res.meta.get("declination_deg"),
            "initial": res.meta["initial"], "diverged_at_s": res.meta["diverged_at_s"],
            "smoothed": res.meta["smoothed"], "gps": res.meta["gps"],
            "dives": [] if res.dives is None else _records(res.dives)}


def _records(table) -> list[dict]:
    """The rows of a table (a DataFrame or a ``gins.io.frame.Frame``) as dicts of Python values, as
    ``DataFrame.to_dict("records")`` gives them."""
    if hasattr(table, "to_dict"):
        return table.to_dict("records")
    cols = {c: table[c].to_numpy().tolist() for c in table.columns}
    return [{c: v[i] for c, v in cols.items()} for i in range(len(table))]


def check_profile(prof: dict, profile_path: str, filters) -> None:
    """Refuse, naming the file, a profile that cannot run ``filters``, before any work is done."""
    from gins.errors import InputError
    from gins.nav.filters import check_profile as check

    try:
        check(prof, filters)
    except InputError as exc:
        raise InputError(f"{profile_path}: {exc}") from None


def filters_of(filt: str) -> list[str]:
    return ["ekf-rk4", "ekf", "kf-rk4"] if filt == "all" else [filt]


def default_filter(lg) -> str:
    """ekf-rk4 for a log with an IMU; dr (dead reckoning) for one without, said on stderr."""
    if "imu" in lg:
        return "ekf-rk4"
    log.warning("%s has no imu stream: using the dead-reckoning filter (dr)", lg.source or "the log")
    return "dr"


def _holdout_windows(ctx, param, holdout) -> tuple[tuple[float, float], ...]:
    """``--holdout-gps T0:T1 ...`` as (t0, t1) windows [s from the log start], parsed when the
    command line is (a malformed window is refused before any work, not after an alignment)."""
    from gins.nav.fixes import parse_window

    out = []
    for h in holdout:
        try:
            out.append(parse_window(h))
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--holdout-gps") from None
    return tuple(out)


def filter_options(fn):
    """The options ``process`` and ``pipeline`` share: GPS use, hold-outs, declination."""
    for opt in reversed([
        click.option("--gps", "gps", type=click.Choice(["auto", "aid", "reference"]), default="auto",
                     show_default=True,
                     help="GPS fixes aid the filter (aid), only score it (reference), or aid when they come in "
                          "surface bursts separated by gaps > 60 s (auto)."),
        click.option("--holdout-gps", "holdout", multiple=True, metavar="T0:T1", callback=_holdout_windows,
                     help="Withhold the fixes between T0 and T1 [s from the log start] from the filter and score "
                          "the solution against them (repeatable)."),
        click.option("--surface-drift", "surface_drift", type=click.Choice(["model", "none"]), default="model",
                     show_default=True,
                     help="dr filter: model the drift at the surface (pinned by the surface fixes), or none: one "
                          "current from the last fix before a dive to the first after it (the Seaglider "
                          "basestation's convention, to compare like for like)."),
        click.option("--heading-aiding", "heading_aiding", type=click.Choice(["auto", "mag", "ahrs", "none"]),
                     default="auto", show_default=True,
                     help="INS filters: the heading measurement: the magnetometer (mag), the ahrs stream's "
                          "orientation heading (ahrs: a ROS Imu orientation, an autopilot's attitude), none, or "
                          "auto: mag when the log has a magnetometer, else ahrs when it has an ahrs heading."),
        click.option("--declination", type=float,
                     help="Magnetic declination [deg, east positive] (default: IGRF at the log's place and date; "
                          "a profile's declination_deg is its calibration site's and is not applied)."),
    ]):
        fn = opt(fn)
    return fn


@click.command()
@click.argument("aligned", metavar="ALIGNED", type=click.Path())
@click.option("-p", "--profile", "profile_path", required=True, type=click.Path(), help="Calibration profile (TOML).")
@click.option("-o", "--output", required=True, type=click.Path(),
              help="Output Parquet folder (nav.parquet; with --filter all one sub-folder per filter).")
@click.option("--filter", "filt", type=click.Choice(["ekf-rk4", "ekf", "kf-rk4", "dr", "all"]), default=None,
              help="ekf-rk4 (default for a log with an IMU), ekf, kf-rk4, dr (dead reckoning without an IMU: "
                   "the default for a log without one), or all three INS filters.")
@click.option("--substeps", type=click.IntRange(1, 100), default=1, show_default=True,
              help="RK4 (or Euler) sub-steps per IMU interval.")
@click.option("--states", type=click.Choice(["15", "21"]), default="15", show_default=True,
              help="15: one Gauss-Markov bias per axis; 21: Gauss-Markov and random-walk parts apart.")
@click.option("--init-lat", type=float,
              help="Initial latitude [deg] (default: the first GPS fix, else the log's home position).")
@click.option("--init-lon", type=float, help="Initial longitude [deg].")
@click.option("--init-heading", type=float,
              help="Initial true heading [deg] (default: from the magnetometer, else the ahrs stream's heading).")
@click.option("--heading-std", type=float,
              help="Heading noise [deg] (default: the profile's [aiding] heading_std_deg, else from the "
                   "magnetometer's noise and the local field; --heading-aiding ahrs: [aiding] "
                   "ahrs_heading_std_deg, else 2; dr: 1).")
@click.option("--speed-std", type=float, help="Speed noise [m/s] (default: profile or 0.02).")
@click.option("--tilt-band", type=float, default=0.05, show_default=True,
              help="Use accelerometer tilt only while |f| is within this fraction of g.")
@click.option("--gate", type=float, default=0.9999, show_default=True, help="Chi-square gate probability.")
@click.option("--smooth/--no-smooth", default=None,
              help="RTS smoother: nav.parquet holds the smoothed solution, forward.parquet the filter's "
                   "(default: on for dr, off for the INS filters).")
@filter_options
@click.option("--mcap", type=click.Path(), help="Also write the solution as MCAP (/nav, /nav/fix, /nav/odom).")
@click.option("--json", "as_json", is_flag=True, help="Print a summary as one JSON object.")
@topic_option
@run_command
def process(aligned, profile_path, output, filt, substeps, states, init_lat, init_lon, init_heading, heading_std,
            speed_std, tilt_band, gate, smooth, gps, holdout, surface_drift, heading_aiding, declination, mcap,
            as_json, topics) -> None:
    """Run the INS/DR filter on ALIGNED (the output of gins align, or any log).

    Strapdown mechanization in ENU with RK4 (or Euler) prediction, the 15- or
    21-state error model, magnetometer (or AHRS) heading, accelerometer tilt, DR velocity
    (speed along the filter's attitude, plus the ocean current when fixes make it
    observable), depth and GPS-fix updates with chi-square gating (and recovery
    from a lock-out), Joseph-form covariance update, closed-loop feedback (ekf,
    ekf-rk4) or an open-loop INS corrected at the output (kf-rk4); optionally
    the RTS smoother. Writes OUT/nav.parquet (and forward.parquet with
    --smooth, dives.parquet for a log with dives).

    \b
    Examples:
      gins process aligned/ -p calibration/estimated.toml -o nav/
      gins process dive.mcap -p glider.toml -o nav/ --smooth --holdout-gps 3000:3400
      gins process husky/ -p calibration/default-mems.toml -o nav/ --gps reference --heading-aiding ahrs
    """
    from gins import profile
    from gins.cli.terminal import Progress
    from gins.io.atomic import check_not_input, scratch_dir
    from gins.io.spill import Scratch
    from gins.nav.filters import Options
    from gins.nav.heading_aiding import describe

    check_not_input(output, [aligned, profile_path])
    if mcap:
        check_not_input(mcap, [aligned, profile_path])
    prof = profile.load(profile_path)
    opts = Options(substeps=substeps, states=int(states), init_lat=init_lat, init_lon=init_lon,
                   init_heading=init_heading, heading_std_deg=heading_std, speed_std=speed_std,
                   tilt_band_g=tilt_band, gate_probability=gate, smooth=smooth, gps=gps,
                   holdout=holdout, declination_deg=declination, heading_aiding=heading_aiding)
    with scratch_dir(output) as tmp, Scratch(Path(tmp) / "input") as scratch:
        inp = open_aligned(aligned, parse_topics(topics), scratch)
        filt = filt or default_filter(inp.view)
        if filt == "dr":
            inp.close()   # the dr filter runs on the log in memory (a log without an IMU is small)
            inp = inp.log if inp.log is not None else load_aligned(aligned, parse_topics(topics))
        check_profile(prof, profile_path, filters_of(filt))
        opts = replace(opts, smooth=filt == "dr" if smooth is None else smooth)
        summary = run_filters(inp, prof, filters_of(filt), opts, output, mcap, [aligned, profile_path],
                              scratch=str(tmp), surface_drift=surface_drift, progress=Progress())
    if as_json:
        click.echo(dumps(summary))
        return
    for f, s in summary.items():
        c = s["counts"]
        used = ", ".join(f"{k} {v['used']}/{v['total']}" + (f" ({v['rejected']} gated)" if v["rejected"] else "")
                         for k, v in c.items() if v["total"])
        div = f"; DIVERGED at t = {s['diverged_at_s']:.0f} s" if s["diverged_at_s"] is not None else ""
        click.echo(f"{f}: {s['epochs']} epochs in {s['seconds']:.1f} s -> {s['output']}; GPS fixes {s['gps']} "
                   f"(--gps); measurements: {used}{div}")
        if s.get("heading_aiding"):
            click.echo(f"  {describe(s['heading_aiding'], s['declination_deg'])}")
        for d in s["dives"]:
            dac = ("no current estimated (no fixes aiding, or no speed)" if d["dac_e"] != d["dac_e"] else
                   f"DAC east {d['dac_e']:+.4f} +- {d['dac_e_std']:.4f}, north {d['dac_n']:+.4f} +- "
                   f"{d['dac_n_std']:.4f} m/s")
            click.echo(f"  dive {d['dive']}: {dac}, max depth {d['max_depth']:.0f} m")

