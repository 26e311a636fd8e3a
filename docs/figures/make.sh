#!/usr/bin/env bash
# The figures of docs/figures, made again from the commands that made them (docs/recording.md names them):
#   report-errors-force-trip.pdf   teleop report --format pdf of a simulator run that trips on force: the
#                                  paper's contact sine on a 12 kN/m wall at 4 mm, 4 s (the trip at about 2.4 s)
#   sweep-heatmap-void-cells.svg   teleop sweep plot --format svg of stiff-walls.toml: the 30 kN/m runs with the
#                                  SMC are void (tripped before their metrics window), hatched and labelled
# Both are byte for byte the same on a rerun with the same matplotlib (MATPLOTLIB below: the version they were
# made with). Usage: bash docs/figures/make.sh [OUT_DIR]  (default: this folder; teleop on PATH, or TELEOP=...)
set -euo pipefail
MATPLOTLIB=3.11.2
here=$(cd "$(dirname "$0")" && pwd)
out=${1:-$here}
teleop=${TELEOP:-teleop}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$out"

# the simulator's trip, then its report's errors figure (the trip's warning on stderr is expected)
$teleop sim paper-contact-sine --set environment.wall_position_m=0.004 \
  --set environment.stiffness_n_per_m=12000.0 --set run.duration_s=4 --out "$work/trip" > /dev/null 2>&1
$teleop report "$work/trip" --format pdf > /dev/null 2>&1
cp "$work/trip/report/errors.pdf" "$out/report-errors-force-trip.pdf"

# the sweep (exit code 3: it has void runs, which is the point), then its heat map
rc=0
$teleop sweep "$here/stiff-walls.toml" --out "$work/sweep" --jobs 1 > /dev/null 2>&1 || rc=$?
if [ "$rc" -ne 3 ]; then
  echo "make.sh: teleop sweep stiff-walls.toml exited $rc, expected 3 (void runs)" >&2
  exit 1
fi
$teleop sweep plot "$work/sweep" --format svg > /dev/null 2>&1
cp "$work/sweep/plots/heatmap-model_following_error_max_m.svg" "$out/sweep-heatmap-void-cells.svg"
echo "make.sh: $out/report-errors-force-trip.pdf, $out/sweep-heatmap-void-cells.svg (matplotlib $MATPLOTLIB made the committed ones)"
