#!/usr/bin/env bash
# The whole test suite from a fresh machine: install, build, cargo test (release), then Slurm for real.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
# HDF5 file locking off in the test process only (see tests/common/mod.rs): the runs under test
# lock their files as usual.
HDF5_USE_FILE_LOCKING=FALSE cargo test --release
# Slurm for real: a one-node controller and daemon here, the run script submitted at 2 ranks.
bash "$(dirname "$0")/slurm/test_local.sh"
