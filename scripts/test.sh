#!/usr/bin/env bash
# The whole test suite from a fresh machine: install, build, cargo test (release), then Slurm for real.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
cargo test --release
# Slurm for real: a one-node controller and daemon here, the run script submitted at 2 ranks.
bash "$(dirname "$0")/slurm/test_local.sh"
