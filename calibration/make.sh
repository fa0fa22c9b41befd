#!/usr/bin/env bash
# Re-make calibration/estimated.toml: what gins calibrate estimates from the bundled sample logs
# (no truth used): the IMU noise from the 2 h static bench (calibrate allan), the magnetometer from
# the tumble (calibrate mag), then the tilt allowance of the ekf-rk4 filter per body axis from the
# two trolley runs (rectangle and line, pooled) with those two (calibrate aiding; its [provenance.aiding] holds the estimate's std).
# Made into a scratch file first: the profile is replaced whole or not at all.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
out="$tmp/estimated.toml"
gins calibrate allan sample_logs/static-bench.mcap -o "$out"
# the field from IGRF at the simulated site and date (the trolley's start, sample_logs/README.md)
gins calibrate mag sample_logs/mag-tumble.mcap -o "$out" --lat 45.78 --lon 126.68 --date 2026-06-01
gins calibrate aiding sample_logs/trolley-rect.mcap sample_logs/trolley-line.mcap -p "$out" -o "$out" --filter ekf-rk4
# the provenance names the inputs by their paths in the repository, not the scratch file's
sed -i "s|$out|calibration/estimated.toml|g" "$out"
mv "$out" calibration/estimated.toml
