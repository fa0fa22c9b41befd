"""The paper's land experiment on real data: robot_localization's Husky bag through the README's commands.

    python benchmarks/husky_bench.py [--bag PATH] [--work DIR] [--readme]

Runs, with this checkout's gins, exactly the commands of README.md's ``gins import rosbag`` section
(import, align, ``gins process`` without heading aiding and with the IMU orientation's heading as
aiding, at the datasheet noise and at the noise measured below, and ``gins report``), plus a naive
dead reckoning (the odometry speed along the AHRS heading made true, computed here), and prints the
table in the paper's Table 3-4 layout: RMSE east / north of each track against the bag's SBAS fixes
(``gins report``'s, the fixes only scoring: ``--gps reference``), with the gated share of each
aiding sensor and the AHRS heading's NIS. ``--readme`` writes the commands and the table between
``<!-- begin:husky -->`` and ``<!-- end:husky -->`` in README.md.

The AHRS heading's noise is measured without the GPS: the heading of the IMU's orientation against
the integrated z gyro (the vehicle's own rotation, exact to its bias over minutes), their offset and a
linear drift removed; the GPS only judges. The bag (BSD-3-Clause) is ``test/test1.bag`` of
https://github.com/cra-ros-pkg/robot_localization, looked for at ``../shared/realdata/ros1-husky``
beside the checkout; without it the script says so and exits 0.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from readme_tables import replace  # the README's marked blocks: one writer

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT.parent / "shared" / "realdata" / "ros1-husky" / "test1.bag"
PROFILE = "calibration/default-mems.toml"
NS = 1_000_000_000

#: (column, what it is, output folder, extra options of gins process)
RUNS = [
    ("ekf-rk4, no heading aiding", "INS + odometry, `--heading-aiding none`", "nav-none",
     ["--heading-aiding", "none"]),
    ("ekf-rk4 + AHRS heading, 2°", "the IMU orientation's heading as aiding, `--heading-aiding ahrs` at the "
     "default 2° std", "nav-ahrs", ["--heading-aiding", "ahrs"]),
    ("ekf-rk4 + AHRS heading, {std}°", "the same at the AHRS heading's measured noise, `--heading-std {std}`",
     "nav-ahrs-measured", ["--heading-aiding", "ahrs", "--heading-std", "{std}"]),
]
#: the one-command path: align, ekf-rk4 with the RTS smoother (heading aiding auto), report
PIPELINE = ["gins", "pipeline", "husky.mcap", "-p", PROFILE, "-o", "pipe", "--filters", "ekf-rk4", "--gps",
            "reference"]
PIPELINE_LABEL = ("`gins pipeline`", "one command: heading aiding auto (the IMU orientation's, 2°), RTS-smoothed")


def commands(bag: str, std: int) -> list[list[str]]:
    """The README's commands, as run (``gins`` is this checkout's)."""
    cmds = [["gins", "import", "rosbag", bag, "-o", "husky.mcap", "--imu-mount", "90,0,-90", "--orientation-frame",
             "nwu"],
            ["gins", "align", "husky.mcap", "-o", "aligned", "--estimate-offsets"]]
    for _, _, out, extra in RUNS:
        cmds.append(["gins", "process", "aligned", "-p", PROFILE, "-o", out, "--filter", "ekf-rk4", "--gps",
                     "reference", *[e.format(std=std) for e in extra]])
    cmds.append(["gins", "report", *[out for _, _, out, _ in RUNS], "--reference", "aligned", "-o", "report"])
    cmds.append(PIPELINE)
    return cmds


def run(cmd: list[str], work: Path, json_out: bool = False) -> str:
    """Run a gins command in ``work`` with this checkout's package; its stdout (the command's JSON with
    ``json_out``)."""
    args = [sys.executable, "-m", "gins.cli.main", *cmd[1:], *(["--json"] if json_out else [])]
    args = [str(ROOT / a) if a == PROFILE else a for a in args]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run(args, cwd=work, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{shlex.join(cmd)} failed ({p.returncode}):\n{p.stderr}")
    return p.stdout


def ahrs_heading_noise(aligned) -> dict:
    """The AHRS heading [deg] against the integrated z gyro (body FLU, heading clockwise), their
    offset and a linear drift (the gyro's bias) fitted out by least squares: RMS and max of the rest."""
    imu, a = aligned["imu"], aligned["ahrs"]
    t = imu["t"].to_numpy() / NS
    yaw = np.r_[0.0, np.cumsum(-np.degrees(imu["gyro_z"].to_numpy()[:-1]) * np.diff(t))]
    ta = a["t"].to_numpy() / NS
    psi = np.degrees(np.unwrap(np.radians(a["heading"].to_numpy(dtype=float))))
    d = psi - np.interp(ta, t, yaw)
    A = np.c_[np.ones_like(ta), ta - ta[0]]
    coef, *_ = np.linalg.lstsq(A, d, rcond=None)
    r = d - A @ coef
    return {"rms_deg": float(np.sqrt(np.mean(r**2))), "max_deg": float(np.abs(r).max()),
            "drift_deg_s": float(coef[1])}


def naive_dead_reckoning(aligned) -> dict:
    """Odometry speed along the AHRS heading (plus the IGRF declination: the heading is magnetic),
    integrated from the first fix; RMSE east / north [m] against the fixes (``gins.nav.baseline``)."""
    from gins.nav.baseline import odometry_dead_reckoning

    return odometry_dead_reckoning(aligned)


def measure(bag: Path, work: Path) -> dict:
    from gins.io import read_log

    cmds = commands(str(bag), 0)
    for c in cmds[:2]:
        run(c, work)
    aligned = read_log(str(work / "aligned"))
    noise = ahrs_heading_noise(aligned)
    std = int(round(noise["rms_deg"]))
    cmds = commands(str(bag), std)
    summaries = {}
    for (_, _, out, _), c in zip(RUNS, cmds[2:-2], strict=True):
        summaries[out] = json.loads(run(c, work, json_out=True))["ekf-rk4"]
    report = json.loads(run(cmds[-2], work, json_out=True))["filters"]   # named by filter, then folder
    rows = []
    for (col, what, out, _), m in zip(RUNS, report.values(), strict=True):
        s = summaries[out]
        rows.append({**_scores(m), "label": (col.format(std=std), what.format(std=std)), "counts": s["counts"],
                     "initial_heading_deg": s["initial"]["heading_deg"], "heading_aiding": s["heading_aiding"]})
    rows.append(_pipeline_row(work))
    return {"commands": [shlex.join(c).replace(str(bag), "test1.bag") for c in cmds], "noise": noise, "std": std,
            "naive": naive_dead_reckoning(aligned), "rows": rows}


def _pipeline_row(work: Path) -> dict:
    from gins.report.build import load_solution

    m = json.loads(run(PIPELINE, work, json_out=True))["filters"]["ekf-rk4"]
    meta = load_solution(str(work / "pipe" / "nav" / "ekf-rk4"))[1].attrs["gins"]["meta"]
    return {**_scores(m), "label": PIPELINE_LABEL, "counts": meta["counts"],
            "initial_heading_deg": meta["initial"]["heading_deg"], "heading_aiding": meta["heading_aiding"]}


def _scores(m: dict) -> dict:
    """RMSEs of a solution in ``gins report``'s metrics: attitude against the ahrs stream, east and
    north against the fixes; the AHRS heading's NIS mean."""
    return {**{q: m["vs_ahrs"][q]["rmse"] for q in ("heading", "pitch", "roll")},
            **{q: m["vs_gps"][q]["rmse"] for q in ("east", "north")},
            "nis_ahrs_heading": m["consistency"]["nis"].get("ahrs_heading", {}).get("mean")}


def _gated(counts: dict) -> str:
    parts = [f"{k} {v['rejected']}/{v['total']} ({100 * v['rejected'] / v['total']:.1f} %)"
             for k, v in counts.items() if v["total"] and k in ("ahrs_heading", "dr_velocity")]
    return ", ".join(parts)


def table(res: dict) -> str:
    """The paper's Table 3-4 layout: a row per quantity (RMSE), a column per track; then the gating."""
    nv, rows = res["naive"], res["rows"]
    cols = ["naive dead reckoning", *[r["label"][0] for r in rows]]
    out = ["| RMSE | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
    for q, name in (("heading", "Heading (deg)"), ("pitch", "Pitch (deg)"), ("roll", "Roll (deg)")):
        naive = "0 (it is that heading)" if q == "heading" else "–"
        what = "the IMU's own orientation" + (" (made true: not the truth)" if q == "heading" else "")
        out.append(f"| {name}, against {what} | {naive} | "
                   + " | ".join(f"{r[q]:.2f}" for r in rows) + " |")
    for q, name in (("east", "East (m)"), ("north", "North (m)")):
        out.append(f"| {name}, against the {nv['fixes']} SBAS fixes | {nv[q]:.1f} | "
                   + " | ".join(f"{r[q]:.1f}" for r in rows) + " |")
    out.append("| AHRS heading NIS mean (dof 1) | – | "
               + " | ".join("–" if r["nis_ahrs_heading"] is None else f"{r['nis_ahrs_heading']:.2f}" for r in rows)
               + " |")
    out.append("| updates gated (chi-square) | – | " + " | ".join(_gated(r["counts"]) for r in rows) + " |")
    out += ["", "- naive dead reckoning: the odometry speed along the IMU orientation's heading plus the IGRF "
            f"declination ({nv['declination_deg']:.2f}°), from the first fix (computed by the script)"]
    out += [f"- {r['label'][0]}: {r['label'][1]}" for r in rows]
    return "\n".join(out)


def readme_block(res: dict) -> str:
    nz = res["noise"]
    init = res["rows"][0]["initial_heading_deg"]
    return "\n".join([
        "<!-- written by benchmarks/husky_bench.py --readme: do not edit by hand -->",
        "```",
        *res["commands"],
        "```",
        "",
        table(res),
        "",
        f"The initial heading is the IMU orientation's over the first 10 s, made true ({init:.1f}°); the "
        f"AHRS heading's measured noise is its difference from the integrated z gyro, offset and drift "
        f"({nz['drift_deg_s']:+.3f}°/s) removed: {nz['rms_deg']:.1f}° RMS, at most {nz['max_deg']:.1f}° "
        f"(`--heading-std {res['std']}`).",
    ])


def write_readme(block: str, path: Path = ROOT / "README.md") -> None:
    path.write_text(replace(path.read_text(), "husky", block))
    print(f"written: {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", type=Path, default=BAG)
    ap.add_argument("--work", type=Path, default=None, help="folder for the commands' outputs (default: temporary)")
    ap.add_argument("--readme", action="store_true", help="write the table into README.md")
    a = ap.parse_args()
    if not a.bag.exists():
        print(f"husky_bench: the bag is not here ({a.bag}): get test/test1.bag of "
              "https://github.com/cra-ros-pkg/robot_localization and pass --bag; nothing measured")
        return
    with tempfile.TemporaryDirectory() as tmp:
        work = a.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        res = measure(a.bag.resolve(), work)
    block = readme_block(res)
    print(block)
    if a.readme:
        write_readme(block)


if __name__ == "__main__":
    main()
