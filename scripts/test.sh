#!/usr/bin/env bash
# The test command: builds the release binaries the integration tests start,
# then runs every test of the workspace (unit, property and integration) and,
# without arguments, the paper's Table 1 through the real processes with
# --strict (README, "Table 1": every row a clean completion; exit 2 if not).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release --workspace --bins
cargo test --release --workspace "$@"
if [ "$#" -eq 0 ]; then
  out=$(mktemp -d)
  trap 'rm -rf "$out"' EXIT
  scripts/paper-table.sh --no-build --strict --no-plots --out-dir "$out"
fi
