#!/usr/bin/env bash
# The whole test suite from a fresh machine: install, build, fmt and clippy, cargo test
# (release), the debug assertions, then Slurm for real.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
# Checks that a test cannot make on this machine (an instruction set the CPU lacks, ParaView
# not installed) are listed here by the tests and counted at the end, never passed unseen.
export THERMOSPH_SKIPPED
THERMOSPH_SKIPPED=$(mktemp /tmp/thermosph-skipped.XXXXXX)
# Layout and lints first, before the long runs.
cargo fmt --check
cargo clippy --release --all-targets --quiet -- -D warnings
# HDF5 file locking off in the test process only (see tests/common/mod.rs): the runs under test
# lock their files as usual.
HDF5_USE_FILE_LOCKING=FALSE cargo test --release
# The debug_assert!s, among them the bounds checks before the pair loop's unchecked indexing:
# the unit tests, and a short 2-rank run of the seed cavity, in the test profile (optimised,
# debug assertions on), whose last snapshot must equal the release build's bitwise.
HDF5_USE_FILE_LOCKING=FALSE cargo test --lib
cargo build --profile test --bin thermosph --quiet
checked=$(mktemp -d /tmp/thermosph-debug.XXXXXX)
for build in debug release; do
  timeout 600 mpirun -n 2 "target/$build/thermosph" run cases/cavity_ra1e5_boussinesq.toml --out "$checked/$build" \
    --max-steps 300 --set resolution.nx=30 > /dev/null
done
python3 scripts/same_run.py "$checked/debug" "$checked/release" --label-a debug --label-b release
# Slurm for real: a one-node controller and daemon here, the run script submitted at 2 ranks.
bash "$(dirname "$0")/slurm/test_local.sh"
# (The unit tests run twice, in release and with debug assertions: each skip counts once.)
if [ -s "$THERMOSPH_SKIPPED" ]; then
  echo "checks skipped on this machine: $(sort -u "$THERMOSPH_SKIPPED" | wc -l)"
  sort -u "$THERMOSPH_SKIPPED"
fi
