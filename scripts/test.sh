#!/usr/bin/env bash
# The test command: builds the release binaries the integration tests start,
# then runs every test of the workspace (unit, property and integration).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release --workspace --bins
cargo test --release --workspace "$@"
