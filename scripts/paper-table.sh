#!/usr/bin/env bash
# Reproduces the paper's Table 1 on the real three-process system: builds the
# release binaries, then runs every law in lockstep (one system at a time, --jobs) on
# the canonical scenario at T = 5 s and T = 20 s and prints, per law, I1 and I2
# next to the paper's values, the residuals over the last 5 s, max |e|, RMS
# torque and the adaptive laws' final θ̂ against the true θ. Writes table.txt,
# table.json, the per-tick series as CSV and PNG plots to an output folder that
# it names at the end.
#
# usage: scripts/paper-table.sh [--json PATH] [--traj-sine A1,W1,A2,W2]
#                               [--horizons 5,20] [--controllers a,b,...]
#                               [--out-dir DIR] [--jobs N] [--no-build] [paper-table options]
#   (scripts/paper-table.sh --help lists every option of the paper-table binary)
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
  (cd "$root" && cargo build --release --quiet --bins) || { echo "paper-table.sh: build failed" >&2; exit 1; }
fi
bin="$root/target/release"
[ -x "$bin/paper-table" ] || { echo "paper-table.sh: $bin/paper-table missing (run without --no-build)" >&2; exit 1; }
if [ "$have_out" = 0 ]; then
  args+=(--out-dir "$root/target/paper-table/$(date +%Y%m%d-%H%M%S)")
fi
# exec: Ctrl-C reaches paper-table, which stops its children and cleans up.
exec "$bin/paper-table" --bin-dir "$bin" "${args[@]}"
