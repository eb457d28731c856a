#!/usr/bin/env bash
# The whole test suite from a fresh machine: install, build, cargo test (release).
set -euo pipefail
source "$(dirname "$0")/setup.sh"
cargo test --release
