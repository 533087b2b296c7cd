#!/usr/bin/env bash
# Starts the three processes (trajectory-gen, controller-daemon, plant-sim) of one
# system: builds the release binaries, then runs the launcher (`arm-launch`,
# crate launcher/) with the same options. The launcher prints the controller's
# status line once per second, stops all three in order on Ctrl-C/SIGTERM,
# restarts a process if --restart asks for it, leaves no process and no
# iceoryx2 resource behind, and prints a summary at the end.
# `scripts/launch.sh --help` (or docs/launcher.md) lists the options.
set -u -o pipefail
# Signals from the first instant: until the launcher runs there is nothing to
# stop, so a Ctrl-C here just ends the script (the launcher installs its own
# handler before it starts anything).
trap 'echo "launch.sh: stopped before the run started" >&2; exit 0' INT TERM
# A reader of our output that goes away (`| tee`, ended by the same Ctrl-C)
# must not kill the launcher half-way through stopping the processes.
trap '' PIPE

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=1; help=0
for a in "$@"; do
  case "$a" in
    --) break ;;
    --no-build) build=0 ;;
    -h|--help) help=1 ;;
  esac
done

# cargo builds into $CARGO_TARGET_DIR when it is set (relative: to the
# directory cargo runs in, $root), not into ./target.
target=${CARGO_TARGET_DIR:-$root/target}
case "$target" in /*) ;; *) target="$root/$target" ;; esac
bin="$target/release"

if [ "$help" = 1 ] && [ -x "$bin/arm-launch" ]; then build=0; fi
if [ "$build" = 1 ]; then
  (cd "$root" && cargo build --release --quiet --bins) || { echo "launch.sh: build failed" >&2; exit 1; }
fi
[ -x "$bin/arm-launch" ] || { echo "launch.sh: $bin/arm-launch missing (run without --no-build)" >&2; exit 1; }

# The launcher takes over this process (same pid: a signal to launch.sh
# reaches it); it calls itself launch.sh in its messages.
exec -a launch.sh "$bin/arm-launch" --bin-dir "$bin" "$@"
