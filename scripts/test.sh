#!/usr/bin/env bash
# Runs every check CI runs: formatting, lints, and the whole test suite.
# Works on a fresh Debian machine as root; installs the system packages it needs.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/deps.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --release -- -D warnings
cargo test --workspace --release
