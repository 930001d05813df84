#!/usr/bin/env bash
# The test command of README.md (and of .ci/run): installs what is missing, builds, runs every
# test of the workspace, unit and multi-process.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
cargo build --workspace --all-targets --locked
cargo test --workspace --locked
