#!/usr/bin/env bash
# The test command: builds the release binaries the integration tests start,
# then runs every test of the workspace (unit, property and integration) and,
# without arguments, the paper's Table 1 through the real processes with
# --strict (README, "Table 1": every row a clean completion; exit 2 if not).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# The binaries the integration tests start, and the test targets, in one
# build: --tests turns the dev-dependencies on, so features resolve as in the
# cargo test runs below and nothing is built twice (a plain --bins build
# resolved without them, and cargo test then rebuilt zenoh and the rest).
cargo build --release --workspace --bins --tests
# The dynamics' live oracle (Pinocchio, pip pin==4.1.0) in a venv cached under
# target/: with DYNAMICS_ORACLE_REQUIRED=1 its test fails rather than skips.
DYNAMICS_ORACLE_PYTHON=$(scripts/oracle-venv.sh)
export DYNAMICS_ORACLE_PYTHON DYNAMICS_ORACLE_REQUIRED=1
# The Python package's venv (python/, PyPI iceoryx2==0.10.0, numpy, pytest),
# cached under target/ and holding the package as it is in the tree.
ARM_CONTROL_PYTHON=$(scripts/python-venv.sh)
export ARM_CONTROL_PYTHON
# Unit tests (lib and bin targets) in parallel. The integration tests (many
# start real processes running a 1 kHz realtime loop) one at a time per
# binary: two realtime systems side by side on a 2-vCPU machine skip periods
# and starve each other's wake-ups (a fresh-clone run recorded 954 of 1200
# ticks, and two learning laws tripped their guard), which is the machine's
# load, not the behaviour under test. RUST_TEST_THREADS overrides.
# Every invocation selects the whole workspace, so cargo resolves the same
# features and builds each dependency once: selecting fewer packages
# (--exclude system-tests) resolved other features and built a second copy of
# some, which filled a CI machine's disk. Integration test targets (--test
# '*': system-tests' and each crate's tests/) run one at a time.
rc=0
cargo test --release --workspace --lib --bins "$@" || rc=$?
cargo test --release --workspace --doc "$@" || rc=$?
RUST_TEST_THREADS=${RUST_TEST_THREADS:-1} cargo test --release --workspace --test '*' "$@" || rc=$?
# The Python package's tests (python/tests: its messages against
# `armctl layouts --json`, its client through the real processes) with this
# build's binaries. The arguments of this script are cargo's
# (--no-fail-fast, ...): none goes to pytest. No cache or bytecode is
# written into the tree.
target=${CARGO_TARGET_DIR:-$PWD/target}
case "$target" in /*) ;; *) target="$PWD/$target" ;; esac
ARM_BIN_DIR="$target/release" PYTHONDONTWRITEBYTECODE=1 \
  "$ARM_CONTROL_PYTHON" -m pytest -q -p no:cacheprovider python/tests || rc=$?
# Each system-test binary runs in an iceoryx2 domain of its own and removes
# the domains of earlier binaries that have ended (tests/leftovers.rs); the
# last binary's empty root and its 16-byte management file are removed here,
# once its process is gone, so that the suite leaves nothing in /dev/shm.
# The same for the Python tests' session domain (pytest<pid>,
# python/tests/conftest.py).
for tag in systest pytest; do
  for d in /dev/shm/iceoryx2-"$(id -u)"-"$tag"* /dev/shm/iox2_"$(id -u)"_"$tag"*; do
    [ -e "$d" ] || continue
    pid=${d##*"$tag"}
    pid=${pid%%[!0-9]*}
    if [ -n "$pid" ] && [ ! -d "/proc/$pid" ]; then rm -rf -- "$d"; fi
  done
done
[ "$rc" -eq 0 ] || exit "$rc"
if [ "$#" -eq 0 ]; then
  out=$(mktemp -d)
  trap 'rm -rf "$out"' EXIT
  scripts/paper-table.sh --no-build --strict --no-plots --out-dir "$out"
fi
