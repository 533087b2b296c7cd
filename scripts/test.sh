#!/usr/bin/env bash
# The test command: builds the release binaries the integration tests start,
# then runs every test of the workspace (unit, property and integration) and,
# without arguments, the paper's Table 1 through the real processes with
# --strict (README, "Table 1": every row a clean completion; exit 2 if not).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release --workspace --bins
# The dynamics' live oracle (Pinocchio, pip pin==4.1.0) in a venv cached under
# target/: with DYNAMICS_ORACLE_REQUIRED=1 its test fails rather than skips.
DYNAMICS_ORACLE_PYTHON=$(scripts/oracle-venv.sh)
export DYNAMICS_ORACLE_PYTHON DYNAMICS_ORACLE_REQUIRED=1
cargo test --release --workspace "$@"
if [ "$#" -eq 0 ]; then
  out=$(mktemp -d)
  trap 'rm -rf "$out"' EXIT
  scripts/paper-table.sh --no-build --strict --no-plots --out-dir "$out"
fi
