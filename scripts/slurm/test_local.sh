#!/usr/bin/env bash
# Slurm for real on this one machine: installs Debian's slurm-wlm and munge (idempotently),
# starts munged, a controller and a node daemon with a private configuration, submits
# scripts/slurm/run.sbatch at 2 ranks with sbatch and waits for it (at most $SLURM_WAIT seconds,
# default 600: a job that does not finish by then is cancelled, and the queue and the daemons'
# logs are printed). Then runs the same case directly under mpirun at 2 ranks and checks that the
# job's summary.json and final snapshot are those of the direct run (the code is bitwise
# reproducible): the same steps, time, Nu, velocity maxima, history and energy budget, and every
# dataset of the final snapshot the same in name, shape, type and bytes. Exits non-zero on any
# difference. Stops the daemons again on exit. Needs root (or sudo) for the packages and munged.
#   scripts/slurm/test_local.sh [WORKDIR]
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
work=${1:-$(mktemp -d /tmp/thermosph-slurm.XXXXXX)}
mkdir -p "$work"/{state,spool,log}
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"

need=()
for pkg in slurm-wlm munge; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
fi
source "$root/scripts/setup.sh"   # Open MPI, HDF5, the release build, the MPI environment

# munge: a key, and the daemon (it refuses root without --force).
[ -s /etc/munge/munge.key ] || $SUDO mungekey --create --keyfile=/etc/munge/munge.key
$SUDO chown munge:munge /etc/munge/munge.key 2>/dev/null || true
$SUDO mkdir -p /run/munge && $SUDO chown munge:munge /run/munge 2>/dev/null || true
pgrep -x munged > /dev/null || $SUDO munged --force

host=$(hostname -s)
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
export SLURM_CONF="$work/slurm.conf"
cat > "$SLURM_CONF" <<CONF
ClusterName=thermosph-local
SlurmctldHost=$host
SlurmUser=$(id -un)
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
cleanup() {
  scontrol shutdown > /dev/null 2>&1 || true
  sleep 1
  [ -f "$work/slurmd.pid" ] && $SUDO kill "$(cat "$work/slurmd.pid")" 2> /dev/null || true
}
trap cleanup EXIT
$SUDO env SLURM_CONF="$SLURM_CONF" slurmctld
$SUDO env SLURM_CONF="$SLURM_CONF" slurmd
for _ in $(seq 30); do
  sinfo -h -o %T 2> /dev/null | grep -qE "idle|mix" && break
  sleep 1
done
sinfo

out="$work/run"
direct="$work/direct"
# The job and the direct run: the same case and arguments.
case_args=("$root/cases/cavity_ra1e5_boussinesq.toml")
run_args=(--max-steps 200 --set resolution.nx=30)
job_name="thermosph-test-$$"
rm -rf "$out" "$direct"   # fresh runs (run.sbatch would continue from a checkpoint left in WORKDIR)
wait_s=${SLURM_WAIT:-600}
echo "submitting run.sbatch at 2 ranks (waiting at most $wait_s s)"
cd "$root"
rc=0
timeout "$wait_s" sbatch --wait --ntasks=2 --time=00:10:00 --job-name="$job_name" --output="$work/job.log" \
  "$here/run.sbatch" "${case_args[@]}" "$out" "${run_args[@]}" || rc=$?
[ -f "$work/job.log" ] && cat "$work/job.log"
if [ "$rc" -eq 124 ]; then
  echo "test_local.sh: the Slurm job did not finish within $wait_s s; the queue:" >&2
  squeue -a -o "%.10i %.20j %.8T %.10M %.20R" >&2 || true
  scancel --name="$job_name" || true
  echo "--- slurmctld log (last 40 lines) ---" >&2; tail -n 40 "$work/log/slurmctld.log" >&2 || true
  echo "--- slurmd log (last 20 lines) ---" >&2; tail -n 20 "$work/log/slurmd.log" >&2 || true
  exit 1
elif [ "$rc" -ne 0 ]; then
  echo "test_local.sh: sbatch --wait exited $rc (the job failed or was not accepted)" >&2
  squeue -a >&2 || true
  tail -n 20 "$work/log/slurmctld.log" >&2 || true
  exit 1
fi

echo "the same case directly: mpirun -n 2"
mpirun -n 2 "$root/target/release/thermosph" run "${case_args[@]}" --out "$direct" "${run_args[@]}" > "$work/direct.log"

python3 - "$out/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
bad = [f"ranks {s['ranks']} (want 2)"] * (s["ranks"] != 2) + [f"steps {s['steps']} (want 200)"] * (s["steps"] != 200)
if bad:
    sys.exit("slurm job: " + ", ".join(bad))
print(f"slurm job: {s['ranks']} ranks, {s['steps']} steps, {s['particle_updates_per_second']:.3e} particle-updates/s")
PY
python3 "$root/scripts/same_run.py" "$out" "$direct" --label-a job --label-b direct
echo "slurm job ok: summary and final snapshot identical to the direct mpirun run"
