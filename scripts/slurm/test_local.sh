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

python3 - "$out" "$direct" <<'PY'
import json, pathlib, sys
import h5py, numpy as np
job, direct = map(pathlib.Path, sys.argv[1:])
s, d = (json.loads((p / "summary.json").read_text()) for p in (job, direct))
bad = []
if s["ranks"] != 2 or d["ranks"] != 2:
    bad.append(f"ranks: job {s['ranks']}, direct {d['ranks']} (want 2)")
if s["steps"] != 200:
    bad.append(f"job steps {s['steps']} (want 200)")
if not s["particle_updates_per_second"] > 0:
    bad.append(f"job particle_updates_per_second {s['particle_updates_per_second']}")
for k in ("steps", "time", "nu_hot", "nu_cold", "u_max", "v_max", "history", "energy_budget"):
    if k not in s or k not in d:
        bad.append(f"summary.json: {k} missing (job {k in s}, direct {k in d})")
    elif s[k] != d[k]:
        bad.append(f"summary.json: {k} differs: job {json.dumps(s[k])[:200]}, direct {json.dumps(d[k])[:200]}")
snaps = [sorted(p.name for p in q.glob("snap_*.h5")) for q in (job, direct)]
if not snaps[0] or snaps[0] != snaps[1]:
    bad.append(f"snapshots: job {snaps[0]}, direct {snaps[1]}")
else:
    final = snaps[0][-1]
    def datasets(path):
        out = {}
        with h5py.File(path, "r") as f:
            f.visititems(lambda name, o: out.__setitem__(name, (o.shape, o.dtype.str, o[()].tobytes())) if isinstance(o, h5py.Dataset) else None)
            out["@step"], out["@time"] = (f.attrs["step"], f.attrs["time"])
        return out
    a, b = datasets(job / final), datasets(direct / final)
    if sorted(a) != sorted(b):
        bad.append(f"{final}: datasets only in the job's {sorted(set(a) - set(b))}, only in the direct run's {sorted(set(b) - set(a))}")
    for name in sorted(set(a) & set(b)):
        if name.startswith("@"):
            if a[name] != b[name]:
                bad.append(f"{final}: attribute {name[1:]}: job {a[name]}, direct {b[name]}")
            continue
        (sa, ta, xa), (sb, tb, xb) = a[name], b[name]
        if (sa, ta) != (sb, tb):
            bad.append(f"{final}: {name}: job {sa} {ta}, direct {sb} {tb}")
        elif xa != xb:
            bad.append(f"{final}: {name}: same shape and type, different bytes")
    print(f"{final}: {len([n for n in a if not n.startswith('@')])} datasets compared")
if bad:
    sys.exit("slurm job differs from the direct run:\n  " + "\n  ".join(bad))
print(f"slurm job ok: {s['ranks']} ranks, {s['steps']} steps, {s['particle_updates_per_second']:.3e} particle-updates/s; "
      "summary and final snapshot identical to the direct mpirun run")
PY
