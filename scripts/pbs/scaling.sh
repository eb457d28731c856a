#!/usr/bin/env bash
# PBS version of scripts/slurm/scaling.sh:
#   scripts/pbs/scaling.sh strong|weak CASE.toml SWEEPDIR NX RANKS...
set -euo pipefail
mode=${1:?strong|weak}; case_file=${2:?case}; sweep=${3:?sweep dir}; nx=${4:?nx}; shift 4
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
mkdir -p "$sweep"
for r in "$@"; do
  n=$nx
  [ "$mode" = weak ] && n=$(python3 -c "print(round($nx * $r ** 0.5))")
  qsub -l "select=1:ncpus=$r:mpiprocs=$r" -N "thermosph-${mode}-$r" -o "$sweep/${mode}_r$r.log" \
    -v "CASE=$case_file,OUT=$sweep/${mode}_r$r,SETS=--set resolution.nx=$n --set run.checkpoint_steps=0" "$here/run.pbs"
done
