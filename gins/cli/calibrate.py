"""``gins calibrate``: sensor calibration commands (allan, mag, aiding)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from gins.cli.common import dumps, parse_topics, run_command, topic_option
from gins.io import read_columns, read_log
from gins.io.atomic import check_file_output, check_not_input

log = logging.getLogger(__name__)


@click.group()
def calibrate() -> None:
    """Calibrate sensors from bench logs; results go into a profile TOML.

    The profile gets each key's unit and meaning in a comment line above it.

    \b
    Examples:
      gins calibrate allan bench.mcap -o imu.toml --plot allan.png
      gins calibrate mag tumble.mcap -o imu.toml --lat 45.78 --lon 126.68 --date 2026-06-01
      gins calibrate aiding run.mcap -p imu.toml -o imu.toml
    """


def _write_profile(out: str, update: dict, inputs: list[str], header: str) -> None:
    from gins import profile

    check_not_input(out, inputs)
    base = profile.load(out) if Path(out).is_file() else {"meta": {"name": Path(out).stem}}
    merged = profile.merge(base, update)
    profile.save(merged, out, header=header)


@calibrate.command()
@click.argument("log_path", metavar="LOG", type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(),
              help="Profile TOML to write; an existing one is merged (other sections kept).")
@click.option("--plot", type=click.Path(), help="Write the ADEV figure (PNG) here.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object (SI units).")
@click.option("--taus-per-decade", type=click.IntRange(2, 50), default=10, show_default=True)
@click.option("--skip", type=float, default=0.0, show_default=True, help="Seconds to skip at the start (warm-up).")
@click.option("--stream", default="imu", show_default=True, help="Stream holding gyro_* and accel_*.")
@click.option("--segment", type=click.Choice(["all", "longest"]), default="all", show_default=True,
              help="'longest': fit the longest gap-free segment instead of refusing a log with gaps.")
@topic_option
@run_command
def allan(log_path, output, plot, as_json, taus_per_decade, skip, stream, segment, topics) -> None:
    """Fit the MEMS noise constants (T, K1, K2, K3 per axis) from a static bench LOG.

    Overlapping Allan deviation of the six axes, the model fit of white noise (K3),
    Gauss-Markov bias instability (K1, T) and random walk (K2) with 95% intervals,
    and the IEEE Std 952 read-offs (N, B, K) for comparison with datasheets.

    \b
    Examples:
      gins calibrate allan sample_logs/static-bench.mcap -o bench.toml --plot allan.png
    """
    from gins.calib import imu_noise

    check_not_input(output, [log_path])
    check_file_output(output)
    # only the IMU stream is decoded, into numpy columns (no DataFrame)
    lg, columns = read_columns(log_path, parse_topics(topics), streams=[stream])
    if stream not in columns or len(columns[stream]["t"]) == 0:   # the error names the streams the log has
        read_log(log_path, parse_topics(topics), warn=False).require([stream], "calibrate allan")
    res = imu_noise.calibrate_columns(columns[stream], lg.source or "log", stream=stream, skip_s=skip,
                                      taus_per_decade=taus_per_decade, segment=segment)
    for w in res["warnings"]:
        log.warning("%s", w)
    _write_profile(output, imu_noise.profile_section(res, log_path), [log_path],
                   header=f"gins calibration profile; [imu] estimated by gins calibrate allan from {log_path}")
    if plot:
        from gins.calib.plots import allan_figure

        allan_figure(res, plot)
    if as_json:
        click.echo(dumps({k: res[k] for k in ("gyro", "accel", "sample_rate_hz", "duration_s", "n_samples",
                                              "taus", "checks", "warnings")}))
    else:
        click.echo(f"{log_path}: {res['n_samples']} samples at {res['sample_rate_hz']:.3f} Hz, "
                   f"{res['duration_s'] / 3600:.2f} h")
        click.echo(imu_noise.datasheet_table(res))
        click.echo(f"profile written: {output}" + (f"; figure: {plot}" if plot else ""))


@calibrate.command("mag")
@click.argument("logs", metavar="LOG...", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(),
              help="Profile TOML to write; an existing one is merged (other sections kept).")
@click.option("--plot", type=click.Path(), help="Write the calibration figure (PNG) here.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object (SI units).")
@click.option("--field-norm", type=float, help="Local field norm [T] (default: IGRF-14 at --lat/--lon/--date "
              "or at the log's first GPS fix and start date).")
@click.option("--lat", type=float, help="Latitude [deg] for the geomagnetic model.")
@click.option("--lon", type=float, help="Longitude [deg] for the geomagnetic model.")
@click.option("--date", help="Date (YYYY-MM-DD) for the geomagnetic model.")
@click.option("--validate", "validate_logs", multiple=True, type=click.Path(),
              help="Log with a reference heading (ahrs stream) to check the calibration on (repeatable).")
@click.option("--no-dip", is_flag=True, help="Do not use the dip-angle constraint even when gravity is known.")
@click.option("--stream", default="mag", show_default=True)
@topic_option
@run_command
def mag_cmd(logs, output, plot, as_json, field_norm, lat, lon, date, validate_logs, no_dip, stream, topics) -> None:
    """Hard- and soft-iron calibration of a magnetometer from LOG... (MCAP, Parquet, or Seaglider .nc).

    Model h = W (m - b), W symmetric positive definite, |h| = F. Algebraic
    ellipsoid start, robust (Huber) refinement with a dip-angle residual when the
    gravity direction is known (accelerometer, or the ahrs pitch and roll), 5-sigma
    outlier rejection; the model (symmetric, diagonal, hard iron) chosen from the
    data. Refuses data that cannot determine the fit.

    \b
    Examples:
      gins calibrate mag sample_logs/mag-tumble.mcap -o mag.toml
      gins calibrate mag p1670093.nc p1670094.nc -o sg.toml --validate p1670096.nc
    """
    import numpy as np

    from gins import profile
    from gins.calib import mag, mag_log

    check_not_input(output, [*logs, *validate_logs])
    check_file_output(output)
    lgs = [_read_any(p, parse_topics(topics)) for p in logs]
    base = profile.load(output) if Path(output).is_file() else {}
    mount = base.get("mag", {}).get("mount", "flu")
    imu_mount = base.get("imu", {}).get("mount", "flu")   # the accelerometer's, for the dip constraint
    sample_notes: list[str] = []
    grav = [{} for _ in lgs]
    parts = [mag_log.samples(lg, stream, not no_dip, mount, notes=sample_notes, imu_mount=imu_mount, gravity=gv)
             for lg, gv in zip(lgs, grav, strict=True)]
    tesla = all(p[5] for p in parts)
    m = np.concatenate([p[1] for p in parts])
    g = np.concatenate([p[2] for p in parts]) if all(p[2] is not None for p in parts) else None
    # each log's accelerometer bias is its own; their leftover uncertainty is taken as one common
    # error of the mean size (exact for one log)
    bias_cov = (np.mean([gv["accel_bias_cov"] for gv in grav], axis=0)
                if g is not None and all("accel_bias_cov" in gv for gv in grav) else None)
    F, decl, f_src = mag_log.field_and_declination(lgs[0], field_norm, lat, lon, date, base.get("mag"))
    W_prior = base.get("mag", {}).get("soft_iron")
    cal = mag.calibrate(m, F, g, np.asarray(W_prior) if W_prior is not None and tesla else None,
                        source=", ".join(logs), tesla=tesla, g_bias_cov=bias_cov)
    cal.notes[:0] = sample_notes
    res = cal.as_dict()
    res["field_source"] = f_src
    res["declination_deg"] = decl
    res["dip_constraint"] = g is not None
    res["input_units"] = "T" if tesla else "counts"
    if validate_logs:
        vl = [_read_any(p, parse_topics(topics)) for p in validate_logs]
        res["validation"] = mag_log.validate(cal, vl, mount, decl, imu_mount)
    update = {"mag": {"mount": mount, "hard_iron_T" if tesla else "hard_iron_counts": cal.hard_iron.tolist(),
                      "soft_iron": cal.soft_iron.tolist(), "field_norm_T": F, "model": cal.model,
                      "input_units": res["input_units"], "norm_residual_pct": cal.norm_residual_pct},
              "provenance": {"mag": {"inputs": list(logs), "field_source": f_src, "coverage": cal.coverage,
                                     "inliers": cal.inliers, "n": cal.n, "condition_number": cal.condition,
                                     "tool": "gins calibrate mag"}}}
    if tesla:   # the heading's white noise and the prior of its bias (gins.nav.aiding)
        update["mag"]["noise_T"] = cal.noise
        err = mag.field_error(cal)
        if np.isfinite(err):
            update["mag"]["field_error_T"] = err
    if decl is not None:
        update["mag"]["declination_deg"] = float(decl)
    if "validation" in res:
        update["provenance"]["mag"]["validation_heading_rms_deg"] = res["validation"]["heading_rms_deg"]
    _write_profile(output, update, [*logs, *validate_logs],
                   header=f"gins calibration profile; [mag] estimated by gins calibrate mag from {', '.join(logs)}")
    if plot:
        from gins.calib.plots import mag_figure

        mag_figure(m, cal, plot, res.get("validation"))
    if as_json:
        click.echo(dumps(res))
        return
    u = "uT" if tesla else "counts"
    k = 1e6 if tesla else 1.0
    click.echo(f"model: {cal.model} ({cal.reason})")
    click.echo(f"hard iron b [{u}]: " + ", ".join(f"{x * k:.4g}" for x in cal.hard_iron))
    click.echo("soft iron W:\n" + "\n".join("  " + "  ".join(f"{x:12.5g}" for x in row) for row in cal.soft_iron))
    d_txt = f"{decl:.2f} deg" if decl is not None else "unknown"
    click.echo(f"field norm F: {F * 1e6:.3f} uT ({f_src}); declination {d_txt}")
    click.echo(f"residual |h| - F: {cal.norm_residual_pct:.3f}% of F (std); inliers {cal.inliers}/{cal.n}; "
               f"coverage {cal.coverage:.0%}; condition {cal.condition:.3g}")
    if cal.dip_std_deg is not None:
        click.echo(f"dip angle {cal.dip_deg:.2f} deg, std {cal.dip_std_deg:.3f} deg")
    for note in cal.notes:
        click.echo(f"note: {note}")
    if "validation" in res:
        v = res["validation"]
        click.echo(f"validation heading error: RMS {v['heading_rms_deg']:.3f} deg, mean {v['heading_mean_deg']:.3f}, "
                   f"max {v['heading_max_deg']:.2f} (n={v['n']})")
    click.echo(f"profile written: {output}" + (f"; figure: {plot}" if plot else ""))


def _read_any(path: str, topics):
    """A log from MCAP, Parquet, or a Seaglider basestation .nc dive."""
    if str(path).endswith(".nc"):
        from gins.io.importers.seaglider import read_dive

        return read_dive(path)
    return read_log(path, topics)


def _check_distinct(paths) -> None:
    """Refuse a log given twice (by another path to it, or a byte-identical copy): pooled, its
    updates would count twice and the estimate's std come out sqrt(2) too small."""
    from gins.calib.imu_noise import file_sha256
    from gins.errors import InputError

    seen: dict = {}
    for p in paths:
        keys = [("path", Path(p).resolve())]
        digest = file_sha256(str(p))
        if digest:
            keys.append(("sha256", digest))
        for key in keys:
            if key in seen:
                raise InputError(f"{p}: the same log as {seen[key]} given twice (pooled, its updates would count "
                                 "twice)")
            seen[key] = p


@calibrate.command("aiding")
@click.argument("log_paths", metavar="LOG...", nargs=-1, required=True, type=click.Path())
@click.option("-p", "--profile", "profile_path", required=True, type=click.Path(),
              help="The calibration profile the filter runs with (its [imu] and [mag]).")
@click.option("-o", "--output", required=True, type=click.Path(),
              help="Profile TOML to write: PROFILE with the estimated [aiding] keys; an existing one is merged "
                   "(other sections kept); may name PROFILE itself.")
@click.option("--filter", "filt", type=click.Choice(["ekf-rk4", "ekf", "kf-rk4"]), default="ekf-rk4",
              show_default=True, help="The filter whose allowance is estimated (each kind's model leaves out "
                                      "its own).")
@click.option("--estimate-offsets/--no-estimate-offsets", default=True, show_default=True,
              help="A log not aligned yet is aligned first, with its clock offsets estimated (as gins pipeline).")
@click.option("--gps", "gps", type=click.Choice(["auto", "aid", "reference"]), default="auto", show_default=True,
              help="GPS fixes aid the filter or only score it (as gins process).")
@click.option("--heading-aiding", "heading_aiding", type=click.Choice(["auto", "mag", "ahrs", "none"]),
              default="auto", show_default=True, help="The heading measurement (as gins process).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object (SI units).")
@topic_option
@run_command
def aiding_cmd(log_paths, profile_path, output, filt, estimate_offsets, gps, heading_aiding, as_json,
               topics) -> None:
    """Estimate the tilt allowance (and the DR direction noise) from the logs' own innovations.

    Innovation covariance matching (Mehra 1970): over the used compensated tilt
    updates E[y y^T] = H P- H^T + R_known + diag(a^2), so a_k^2 is the innovations'
    mean excess on body axis k over what the filter's model says (weighted 1/S, at
    least 1e-4 m/s^2), the filter re-run at the new values until they move by less
    than 5%. Several LOGs of one vehicle are pooled (each run on its own). The DR
    velocity's direction noise alike from the excess across the path, written only
    when well defined. Needs no truth: an IMU, a speed log and the vehicle's aiding.
    Writes [aiding.tilt_model_std_by_filter] (x, y, z; [aiding] direction_std_deg)
    and [provenance.aiding] (the estimates' std, the updates they rest on).

    \b
    Examples:
      gins calibrate aiding sample_logs/trolley-rect.mcap -p calibration/estimated.toml -o trolley.toml
      gins calibrate aiding run1.mcap run2.mcap -p vehicle.toml -o vehicle.toml
    """
    import copy

    import numpy as np

    from gins import profile
    from gins.align import align
    from gins.calib import aiding
    from gins.cli.process import check_profile
    from gins.cli.terminal import Progress

    check_not_input(output, list(log_paths))
    check_file_output(output)
    _check_distinct(log_paths)
    prof = profile.load(profile_path)
    check_profile(prof, profile_path, [filt])
    same = Path(output).resolve() == Path(profile_path).resolve()
    # an existing output is merged into: read (and so checked) before the runs, not after them
    existing = profile.load(output) if not same and Path(output).is_file() else None
    pr = Progress()
    logs, hows = [], []
    for log_path in log_paths:
        lg = read_log(log_path, parse_topics(topics))
        lg.require(["imu", "speed"], "calibrate aiding")
        if "align" in lg.meta:
            hows.append("aligned by gins align")
        else:
            pr.step(f"aligning {log_path}" + (" (clock offsets estimated)" if estimate_offsets else ""))
            lg = align(lg, estimate=estimate_offsets, progress=pr.fraction).log
            pr.done()
            hows.append("aligned here, clock offsets estimated" if estimate_offsets else "aligned here, no offsets")
        logs.append(lg)
    how = hows[0] if len(set(hows)) == 1 else "; ".join(f"{p}: {h}" for p, h in zip(log_paths, hows, strict=True))
    pr.step(f"calibrate aiding ({filt}" + (f", {len(logs)} logs pooled)" if len(logs) > 1 else ")"))
    from gins.nav.filters import Options

    res = aiding.calibrate(logs, prof, filt, Options(gps=gps, heading_aiding=heading_aiding), progress=pr.note)
    pr.done()
    if res.tilt.gated > aiding.MAX_GATED:
        log.warning("%.1f%% of the compensated tilt updates were gated (the gate's own share 0.01%%): the allowance "
                    "matches the used ones, a censored sample of heavy-tailed innovations; the gated stay gated",
                    100 * res.tilt.gated)
    if not res.converged:
        log.warning("the tilt allowance did not settle within %d runs (last %s m/s^2): written as it stands",
                    aiding.MAX_ITERATIONS, aiding.axes_text(res.tilt_model_std))
    update = aiding.profile_section(res, list(log_paths), profile_path, prof, how)
    base = prof if existing is None else existing
    if existing is not None:
        other = {k: v for k, v in base.items() if k not in ("aiding", "provenance", "meta")}
        mine = {k: v for k, v in prof.items() if k not in ("aiding", "provenance", "meta")}
        if other != mine:
            log.warning("%s's sensor sections differ from %s's, with which the allowance was estimated",
                        output, profile_path)
    base = copy.deepcopy(base)
    base.get("provenance", {}).pop("aiding", None)   # this run's record replaces an earlier one whole
    if res.direction_std_deg is None:   # not estimated: the value the runs used, PROFILE's (or none)
        if "direction_std_deg" in prof.get("aiding", {}):
            update["aiding"]["direction_std_deg"] = prof["aiding"]["direction_std_deg"]
        else:
            base.get("aiding", {}).pop("direction_std_deg", None)
    profile.save(profile.merge(base, update), output,
                 header=f"gins calibration profile; [aiding] estimated by gins calibrate aiding from "
                        f"{' '.join(log_paths)} with {profile_path}")
    t, d = res.tilt, res.dr
    vstd = [float(v) if np.isfinite(v) else None for v in aiding.tilt_std(t)]
    if as_json:
        click.echo(dumps({"tilt_model_std": res.tilt_model_std, "tilt_model_std_std": vstd,
                          "tilt_excess_var": [float(v) for v in t.var],
                          "tilt_excess_var_std": [float(v) for v in t.var_std], "tilt_updates": t.n,
                          "tilt_updates_effective": [float(v) for v in t.n_effective], "tilt_gated_share": t.gated,
                          "direction_std_deg": res.direction_std_deg,
                          "direction": res.direction_reason,
                          "direction_excess_var": d.var if d is not None else None,
                          "direction_excess_var_std": d.var_std if d is not None else None,
                          "converged": res.converged, "runs": res.history, "nis": res.nis,
                          "nis_used_tilt": res.nis_used_tilt, "nis_used_tilt_per_axis": res.nis_used_tilt_axis,
                          "filter": filt, "output": output}))
        return
    ax = ", ".join(f"{k} {v:.3g}" + (" (the floor)" if s is None else f" +- {s:.2g}")
                   for k, v, s in zip("xyz", res.tilt_model_std, vstd, strict=True))
    per = ", ".join(f"{k} {v:.3f}" for k, v in zip("xyz", res.nis_used_tilt_axis, strict=True))
    click.echo(f"[aiding.tilt_model_std_by_filter] {filt} = [{ax}] m/s^2 ({t.n} compensated tilt updates used, "
               f"{t.gated:.1%} gated; last runs' tilt NIS {res.nis_used_tilt:.3f} over the used (per axis {per}), "
               f"{res.nis.get('tilt', float('nan')):.3f} with the gated, of 3; {len(res.history)} runs"
               + ("" if res.converged else ", NOT settled") + ")")
    if res.direction_std_deg is not None:
        click.echo(f"direction_std_deg = {res.direction_std_deg:.4g} +- {d.value_std / aiding.DEG:.2g} deg "
                   f"({d.n} DR velocity updates)")
    else:
        click.echo(f"direction_std_deg not estimated: {res.direction_reason}")
    click.echo(f"profile written: {output}")
