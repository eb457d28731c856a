#!/usr/bin/env bash
# The main job: the seed case (differentially heated cavity, Ra = 1e5, Boussinesq) on 2 ranks,
# run to steady state, printing Nu and the velocity maxima next to de Vahl Davis (1983).
# Extra arguments go to `thermosph run` (e.g. --out DIR, --set resolution.nx=100); the output
# folder is out/seed unless --out is given.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
args=("$@")
case " $* " in
  *" --out "*|*" --out="*) ;;
  *) args+=(--out out/seed) ;;
esac
mpirun -n 2 target/release/thermosph run cases/cavity_ra1e5_boussinesq.toml "${args[@]}"
