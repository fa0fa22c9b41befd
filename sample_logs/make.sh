#!/usr/bin/env bash
# Re-make the bundled sample logs (exact commands; deterministic: same arguments, code and
# libraries, same bytes; see README.md for the four re-written from earlier runs).
# Every file has message indexes, a summary and statistics.
set -euo pipefail
cd "$(dirname "$0")"
gins simulate static-bench -o static-bench.mcap --duration 7200 --imu-rate 50 --seed 1 \
    --no-clean --truth-rate 1 --zstd-level 19
gins simulate mag-tumble -o mag-tumble.mcap --duration 300 --imu-rate 50 --aiding-rate 10 --seed 2 \
    --no-clean --truth-rate 1 --zstd-level 19
gins simulate trolley-line -o trolley-line.mcap --duration 300 --seed 3 --zstd-level 19
gins simulate trolley-rect -o trolley-rect.mcap --duration 330 --seed 4 --zstd-level 19
gins simulate glider-sawtooth -o glider-sawtooth.mcap --duration 3600 --imu-rate 10 --aiding-rate 1 \
    --seed 5 --no-clean --truth-rate 1 --zstd-level 19
ls -l *.mcap
du -ch *.mcap | tail -1
