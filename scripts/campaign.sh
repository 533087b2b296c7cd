#!/usr/bin/env bash
# The campaign (issue 11, item 5): laws x scenarios x seeds, each run in
# lockstep through the three real processes (two systems at a time), on the
# default campaign file campaign/default.toml: the paper trajectory, 20
# random sums of sines, a payload step and a drop at t = 10 s, sensor noise
# with quantisation, one tick of actuator delay and a +-20 % nominal model.
# Prints the ranking per scenario (median and worst over the seeds) and
# writes table.md, results.json, runs.csv, ranking.csv and plots/*.png to an
# output folder that it names at the end.
#
# usage: scripts/campaign.sh [--file PATH] [--laws a,b] [--scenarios a,b]
#                            [--max-seeds N] [--duration S] [--jobs N]
#                            [--json PATH] [--out-dir DIR] [--no-build] [campaign options]
#   (scripts/campaign.sh --help lists every option of the campaign binary)
set -eu -o pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=1
args=()
have_out=0
for a in "$@"; do
  case "$a" in
    --no-build) build=0 ;;
    --out-dir|--out-dir=*) have_out=1; args+=("$a") ;;
    *) args+=("$a") ;;
  esac
done
if [ "$build" = 1 ]; then
  (cd "$root" && cargo build --release --quiet --bins) || { echo "campaign.sh: build failed" >&2; exit 1; }
fi
bin="${CARGO_TARGET_DIR:-$root/target}/release"
[ -x "$bin/campaign" ] || { echo "campaign.sh: $bin/campaign missing (run without --no-build)" >&2; exit 1; }
if [ "$have_out" = 0 ]; then
  args+=(--out-dir "$root/target/campaign/$(date +%Y%m%d-%H%M%S)")
fi
# exec: Ctrl-C reaches the campaign, which stops its runs and cleans up.
exec "$bin/campaign" --bin-dir "$bin" "${args[@]}"
