#!/usr/bin/env bash
# Submit a strong or weak scaling sweep of run.sbatch over rank counts:
#   scripts/slurm/scaling.sh strong|weak CASE.toml SWEEPDIR NX RANKS... [-- --set key=value ...]
# strong: resolution.nx = NX at every rank count; weak: nx = NX sqrt(ranks) (the same particles
# per rank). Each run goes to SWEEPDIR/<mode>_r<ranks>; gather the table and plot with
#   python3 scripts/scaling_table.py SWEEPDIR
set -euo pipefail
mode=${1:?strong|weak}; case_file=${2:?case}; sweep=${3:?sweep dir}; nx=${4:?nx}; shift 4
ranks=(); while [ $# -gt 0 ] && [ "$1" != "--" ]; do ranks+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
mkdir -p "$sweep"
for r in "${ranks[@]}"; do
  n=$nx
  [ "$mode" = weak ] && n=$(python3 -c "print(round($nx * $r ** 0.5))")
  sbatch --ntasks="$r" --job-name="thermosph-${mode}-$r" --output="$sweep/${mode}_r$r.log" \
    "$here/run.sbatch" "$case_file" "$sweep/${mode}_r$r" --set "resolution.nx=$n" --set run.checkpoint_steps=0 "$@"
done
