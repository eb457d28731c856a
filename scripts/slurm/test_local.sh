#!/usr/bin/env bash
# Slurm for real on this one machine: installs Debian's slurm-wlm and munge (idempotently),
# starts munged, a controller and a node daemon with a private configuration, submits
# scripts/slurm/run.sbatch at 2 ranks with sbatch, waits for it and checks its summary.json.
# Stops the daemons again on exit. Needs root (or sudo) for the packages and munged.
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
echo "submitting run.sbatch at 2 ranks"
cd "$root"
sbatch --wait --ntasks=2 --time=00:10:00 --output="$work/job.log" "$here/run.sbatch" \
  "$root/cases/cavity_ra1e5_boussinesq.toml" "$out" --max-steps 200 --set resolution.nx=30
cat "$work/job.log"
python3 - "$out/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
assert s["ranks"] == 2, f"ranks {s['ranks']}"
assert s["steps"] == 200, f"steps {s['steps']}"
assert s["nu_hot"] >= 0 and s["particle_updates_per_second"] > 0
print(f"slurm job ok: {s['ranks']} ranks, {s['steps']} steps, {s['particle_updates_per_second']:.3e} particle-updates/s")
PY
