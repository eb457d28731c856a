#!/usr/bin/env bash
# One thermosph run as a Slurm job. The rank count is the job's task count:
#   sbatch --ntasks=4 scripts/slurm/run.sbatch CASE.toml OUTDIR [--set key=value ...]
# Slurm sends SIGTERM before the time limit (--signal gives more notice): the run then writes a
# checkpoint and exits cleanly, and resubmitting the same command continues it (the script
# passes --restart latest whenever OUTDIR holds a checkpoint).
#SBATCH --job-name=thermosph
#SBATCH --ntasks=2
#SBATCH --time=01:00:00
#SBATCH --signal=TERM@120
#SBATCH --output=thermosph-%j.log
set -euo pipefail
case_file=${1:?usage: sbatch [--ntasks=N] run.sbatch CASE.toml OUTDIR [--set key=value ...]}
out=${2:?usage: sbatch [--ntasks=N] run.sbatch CASE.toml OUTDIR [--set key=value ...]}
shift 2
# Slurm runs a copy of this script from its spool: find the binary from the submit folder.
bin=${THERMOSPH:-${SLURM_SUBMIT_DIR:-$PWD}/target/release/thermosph}
[ -x "$bin" ] || bin=$(command -v thermosph)
restart=()
if compgen -G "$out/checkpoint_*.h5" > /dev/null; then restart=(--restart latest); fi
# exec: the signal Slurm sends to the batch step reaches mpirun, which forwards it to the ranks.
exec mpirun -n "${SLURM_NTASKS:-2}" "$bin" run "$case_file" --out "$out" "${restart[@]}" "$@"
