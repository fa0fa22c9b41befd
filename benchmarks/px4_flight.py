"""PX4 sample.ulg through gins against the autopilot: the README's real-flight figure and table.

    gins import ulog ../shared/realdata/px4-ulog/sample.ulg -o sample.mcap
    gins pipeline sample.mcap -p calibration/px4-auav-x21.toml -o px4-out --filters ekf-rk4 \\
        --init-lat 47.4 --init-lon 8.5 --declination 0
    python benchmarks/px4_flight.py px4-out [--figure docs/figures/px4-sample-attitude.png] [--variants]
    python benchmarks/px4_flight.py --readme [--work DIR]

Reads the pipeline's ``aligned/`` and ``nav/ekf-rk4/`` (smoothed ``nav.parquet`` and the filter's
``forward.parquet``), prints the RMS of heading, pitch and roll minus the autopilot's
``vehicle_attitude`` (interpolated to the solution's stamps; computed here, not by ``gins
report``) and draws the figure: the attitude beside the autopilot's, the differences, and the
rotation rate. ``--variants`` also runs ekf-rk4 (forward) on the same aligned log with the
default-mems profile and with the tilt's rotation gate off, to show what each change did.
``--readme`` runs the two commands above itself (this checkout's gins, on
``../shared/realdata/px4-ulog/sample.ulg`` beside the checkout: PX4/pyulog's ``test/sample.ulg``,
https://github.com/PX4/pyulog), then the variants and the figure, and writes the table between
``<!-- begin:px4 -->`` and ``<!-- end:px4 -->`` in README.md; without the log it says so and exits 0.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from gins import frames, profile
from gins.io import read_log
from gins.units import NS

ROOT = Path(__file__).resolve().parents[1]
ULOG = ROOT.parent / "shared" / "realdata" / "px4-ulog" / "sample.ulg"
FIGURE = ROOT / "docs" / "figures" / "px4-sample-attitude.png"
COMMANDS = [["gins", "import", "ulog", "../shared/realdata/px4-ulog/sample.ulg", "-o", "sample.mcap"],
            ["gins", "pipeline", "sample.mcap", "-p", "calibration/px4-auav-x21.toml", "-o", "px4-out",
             "--filters", "ekf-rk4", "--init-lat", "47.4", "--init-lon", "8.5", "--declination", "0"]]


def differences(nav: pd.DataFrame, ahrs: pd.DataFrame) -> dict[str, np.ndarray]:
    """Heading/pitch/roll of ``nav`` minus the reference's at nav's stamps [deg] (heading wrapped)."""
    t, ta = nav["t"].to_numpy(), ahrs["t"].to_numpy()
    out = {}
    for c in ("heading", "pitch", "roll"):
        ref = np.interp(t, ta, np.degrees(np.unwrap(np.radians(ahrs[c].to_numpy()))))
        out[c] = frames.wrap_180(nav[c].to_numpy() - ref)
    return out


def rms_of(d: dict[str, np.ndarray]) -> dict[str, float]:
    return {c: float(np.sqrt(np.mean(d[c] ** 2))) for c in ("heading", "pitch", "roll")}


def rms(d: dict[str, np.ndarray]) -> str:
    r = rms_of(d)
    return " / ".join(f"{r[c]:.3f}" for c in ("heading", "pitch", "roll"))


def gated(counts: dict) -> str:
    """"heading 0 of 5,997, tilt 0 of 5,609; 4 heading recoveries" from a run's counts."""
    txt = ", ".join(f"{k} {c['rejected']:,} of {c['total']:,}" for k in ("heading", "tilt")
                    if (c := counts.get(k)) and c["total"])
    rec = ", ".join(f"{c['recoveries']} {k}" for k in ("heading", "tilt") if (c := counts.get(k)) and c["recoveries"])
    return txt + (f"; {rec} recoveries" if rec else "")


def variants(aligned, declination: float, verbose: bool = True) -> list[dict]:
    """ekf-rk4 (forward) with default-mems, with px4-auav-x21 without the tilt's rotation gate, and with
    px4-auav-x21: rows {name, rms (deg), counts}."""
    from gins.nav.filters import Options, run_filter

    opts = Options(init_lat=47.4, init_lon=8.5, declination_deg=declination)
    px4 = profile.load(ROOT / "calibration" / "px4-auav-x21.toml")
    runs = {"default-mems": profile.load(ROOT / "calibration" / "default-mems.toml"),
            "px4-auav-x21, tilt rotation gate off": {**px4, "aiding": {"tilt_max_rate_deg_s": 1e4}},
            "px4-auav-x21": px4}
    rows = []
    for name, prof in runs.items():
        res = run_filter(aligned, prof, "ekf-rk4", opts)
        d = differences(res.nav, aligned["ahrs"])
        rows.append({"name": name, "rms": rms_of(d), "counts": res.counts})
        if verbose:
            print(f"forward, {name}: heading / pitch / roll RMS {rms(d)} deg; gated {gated(res.counts)}")
    return rows


def figure(nav: pd.DataFrame, ahrs: pd.DataFrame, imu: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = imu["t"].iloc[0]
    t, ta, ti = ((x["t"].to_numpy() - t0) / NS for x in (nav, ahrs, imu))
    d = differences(nav, ahrs)
    fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    for k, c in enumerate(("heading", "pitch", "roll")):
        if c != "heading":
            ax[0].plot(ta, ahrs[c], color=f"C{k}", lw=3, alpha=0.35, label=f"{c}, autopilot")
            ax[0].plot(t, nav[c], color=f"C{k}", lw=0.8, label=f"{c}, gins ekf-rk4")
        ax[1 + (k > 0)].plot(t, d[c], color=f"C{k}", lw=0.8,
                             label=f"{c}: RMS {np.sqrt(np.mean(d[c] ** 2)):.2f} deg")
    ax[0].set_ylabel("pitch, roll [deg]")
    ax[0].legend(ncol=2, fontsize=8, loc="upper right")
    ax[1].set_ylabel("heading diff [deg]")
    ax[2].set_ylabel("pitch, roll diff [deg]")
    for a in ax[1:3]:
        a.axhline(0, color="k", lw=0.5)
        a.legend(fontsize=8)
    w = np.degrees(np.linalg.norm(imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy(), axis=1))
    ax[3].plot(ti, w, color="k", lw=0.6)
    ax[3].axhline(30, color="C3", lw=0.8, ls="--", label="tilt update gate (30 deg/s, 0.5 s hold)")
    ax[3].set_ylabel("|rate| [deg/s]")
    ax[3].set_xlabel("time from the first IMU sample [s]")
    ax[3].legend(fontsize=8)
    fig.suptitle("PX4 sample.ulg (AUAV-X2.1): gins ekf-rk4 + RTS smoother vs the autopilot's vehicle_attitude")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure: {path}")


def table(smoothed: dict, forward: dict, counts: dict, var: list[dict]) -> str:
    """The README's table: the pipeline's smoothed and forward solutions, then the variants."""
    by = {v["name"]: v for v in var}
    rows = [("`gins pipeline` (RTS-smoothed), `px4-auav-x21`", smoothed, counts),
            ("forward filter, `px4-auav-x21`", forward, counts),
            ("forward, `px4-auav-x21` without the tilt's rotation gate",
             *_rc(by["px4-auav-x21, tilt rotation gate off"])),
            ("forward, `default-mems`", *_rc(by["default-mems"]))]
    out = ["| ekf-rk4 against `vehicle_attitude`, RMS | heading | pitch | roll | updates gated (chi-square) |",
           "| --- | --- | --- | --- | --- |"]
    for label, r, c in rows:
        out.append(f"| {label} | {r['heading']:.2f}° | {r['pitch']:.2f}° | {r['roll']:.2f}° | {gated(c)} |")
    return "\n".join(out)


def _rc(v: dict) -> tuple[dict, dict]:
    return v["rms"], v["counts"]


def run_commands(work: Path) -> Path:
    """The README's two commands in ``work`` with this checkout's gins; the pipeline's output folder."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for cmd in COMMANDS:
        args = [sys.executable, "-m", "gins.cli.main", *cmd[1:]]
        args = [str(ULOG) if a.endswith("sample.ulg") else str(ROOT / a) if a.startswith("calibration/") else a
                for a in args]
        p = subprocess.run(args, cwd=work, env=env, capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr}")
    return work / "px4-out"


def readme(work: Path | None) -> None:
    from readme_tables import replace  # the README's marked blocks: one writer

    if not ULOG.exists():
        print(f"px4_flight: the log is not here ({ULOG}): get test/sample.ulg of https://github.com/PX4/pyulog; "
              "nothing measured")
        return
    with tempfile.TemporaryDirectory() as tmp:
        w = work or Path(tmp)
        w.mkdir(parents=True, exist_ok=True)
        out = run_commands(w)
        aligned = read_log(out / "aligned")
        sub = out / "nav" / "ekf-rk4"
        nav, fwd = pd.read_parquet(sub / "nav.parquet"), pd.read_parquet(sub / "forward.parquet")
        from gins.report.build import load_solution

        counts = load_solution(str(sub))[1].attrs["gins"]["meta"]["counts"]
        smoothed, forward = rms_of(differences(nav, aligned["ahrs"])), rms_of(differences(fwd, aligned["ahrs"]))
        var = variants(aligned, float(aligned.meta.get("declination_deg", 0.0)), verbose=False)
        figure(nav, aligned["ahrs"], aligned["imu"], FIGURE)
    block = "<!-- written by benchmarks/px4_flight.py --readme: do not edit by hand -->\n" + \
        table(smoothed, forward, counts, var)
    print(block)
    print(json.dumps({"smoothed": smoothed, "forward": forward}))
    path = ROOT / "README.md"
    path.write_text(replace(path.read_text(), "px4", block))
    print(f"written: {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, nargs="?", help="the gins pipeline output folder")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--variants", action="store_true")
    ap.add_argument("--readme", action="store_true", help="run the README's commands and write its table")
    ap.add_argument("--work", type=Path, default=None, help="--readme: folder for the outputs (default: temporary)")
    a = ap.parse_args()
    if a.readme:
        readme(a.work)
        return
    if a.out is None:
        ap.error("give the pipeline's output folder, or --readme")
    aligned = read_log(a.out / "aligned")
    ahrs = aligned["ahrs"]
    nav = pd.read_parquet(a.out / "nav" / "ekf-rk4" / "nav.parquet")
    fwd_path = a.out / "nav" / "ekf-rk4" / "forward.parquet"
    print(f"smoothed: heading / pitch / roll RMS {rms(differences(nav, ahrs))} deg")
    if fwd_path.exists():
        print(f"forward:  heading / pitch / roll RMS {rms(differences(pd.read_parquet(fwd_path), ahrs))} deg")
    if a.figure:
        figure(nav, ahrs, aligned["imu"], a.figure)
    if a.variants:
        variants(aligned, float(aligned.meta.get("declination_deg", 0.0)))


if __name__ == "__main__":
    main()
