#!/usr/bin/env bash
# The Slurm test (issue #18): a one-node Slurm cluster on this machine (Debian's slurmctld,
# slurmd and munge), the smoke profile submitted exactly as `bench-splits --emit-slurm` writes
# it, and the merged metrics.csv compared byte for byte with a plain `bench-splits --profile
# smoke` on the same machine.
#
# The cluster needs no systemd and no cgroups (proctrack/linuxproc, task/none, no accounting
# daemon), so it also comes up in a container. Every daemon runs from a private directory
# under the target directory and is stopped when the script exits. Needs root (CI runs as
# root); where Slurm cannot be installed (not root, no apt-get) it says so and skips.
#
#   bash .ci/slurm.sh          # install if needed, start the cluster, run the test, stop
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
target=${CARGO_TARGET_DIR:-$root/target}
work=$target/slurm-ci

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
  || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
  if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
    echo "slurm.sh: SKIPPED: Slurm is not installed and cannot be (needs root and apt-get)" >&2
    exit 0
  fi
  apt-get update
  DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
    slurmd slurmctld slurm-client munge
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "slurm.sh: SKIPPED: starting munged, slurmctld and slurmd needs root" >&2
  exit 0
fi

rm -rf "$work"
mkdir -p "$work/state" "$work/spool" "$work/munge" "$work/jobs"
chown munge: "$work/munge"

stop() {
  # Only the daemons this script started, by their pid files; wait until they are gone.
  local f pid
  for f in "$work/slurmd.pid" "$work/slurmctld.pid" "$work/munge/munged.pid"; do
    pid=$(cat "$f" 2>/dev/null || true)
    [ -n "$pid" ] || continue
    kill "$pid" 2>/dev/null || continue
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
  done
}
trap stop EXIT

# munge: its own socket, so that a munged already running on the machine is left alone.
socket=$work/munge/munge.socket
if [ ! -s /etc/munge/munge.key ]; then
  mungekey --create --keyfile /etc/munge/munge.key
  chown munge: /etc/munge/munge.key
fi
runuser -u munge -- munged --socket="$socket" --pid-file="$work/munge/munged.pid" \
  --log-file="$work/munge/munged.log" --seed-file="$work/munge/munged.seed"

# slurm.conf of one node: this machine as `slurmd -C` reports it, reached on 127.0.0.1.
# A job that asks for more than the node has is refused at submission (EnforcePartLimits)
# instead of pending forever; a failed job cancels its dependents (kill_invalid_depend);
# finished jobs stay visible to scontrol for an hour (MinJobAge).
host=$(hostname -s)
node=$(slurmd -C | head -n 1)
cpus=$(sed -n 's/.* CPUs=\([0-9]*\).*/\1/p' <<<"$node")
export SLURM_CONF=$work/slurm.conf
cat >"$SLURM_CONF" <<EOF
ClusterName=graphop-ci
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=6817
SlurmdPort=6818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$socket
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
MinJobAge=3600
DependencyParameters=kill_invalid_depend
EnforcePartLimits=ALL
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 60); do
  state=$(sinfo --noheader --format=%T 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 1
done
if [ "$state" != idle ]; then
  echo "slurm.sh: the node did not come up (state '$state')" >&2
  tail -n 30 "$work/slurmctld.log" "$work/slurmd.log" >&2 || true
  exit 1
fi
echo "slurm.sh: one-node cluster up ($node)"

# The reference: the smoke profile in one process.
cargo build --release -p xtask
plain=$work/plain
t0=$SECONDS
cargo xtask bench-splits --profile smoke --out "$plain"
echo "slurm.sh: plain bench-splits in $((SECONDS - t0)) s"

# The same profile as a job array, written by --emit-slurm with its default resources and
# submitted by its own submit.sh (preparation, then the cells, then the merge).
cluster=$work/cluster
cargo xtask bench-splits --profile smoke --out "$cluster" --emit-slurm "$work/jobs"
t0=$SECONDS
# Submitted from elsewhere: the jobs must find the checkout themselves.
submitted=$(cd / && bash "$work/jobs/submit.sh") || {
  echo "slurm.sh: submitting the emitted job array failed (above)" >&2
  exit 1
}
echo "$submitted"
report=$(sed -n 's/^Submitted batch job \([0-9]*\)$/\1/p' <<<"$submitted")
[ -n "$report" ] || { echo "slurm.sh: submit.sh printed no job id" >&2; exit 1; }

job_state() { scontrol show job "$1" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | sort -u; }
deadline=$((SECONDS + ${GRAPHOP_SLURM_TIMEOUT:-1800}))
while :; do
  state=$(job_state "$report")
  case "$state" in
    PENDING | RUNNING | CONFIGURING | COMPLETING | "") ;;
    *) break ;;
  esac
  stuck=$(squeue --noheader --states=PENDING --format="%i %j %r" \
    | grep -E "PartitionConfig|BadConstraints|ReqNodeNotAvail|DependencyNeverSatisfied" || true)
  if [ -n "$stuck" ]; then
    echo "slurm.sh: jobs that can never start:" >&2
    echo "$stuck" >&2
    exit 1
  fi
  if [ "$SECONDS" -ge "$deadline" ]; then
    echo "slurm.sh: the jobs did not finish in time:" >&2
    squeue --format="%.10i %.30j %.10T %R" >&2
    exit 1
  fi
  sleep 5
done
echo "slurm.sh: job array finished in $((SECONDS - t0)) s"
# Every job and array task of the run must have completed.
failed=$(scontrol show job --oneliner | grep -v "JobState=COMPLETED" || true)
if [ -n "$failed" ]; then
  echo "slurm.sh: jobs that did not complete:" >&2
  echo "$failed" | sed -n 's/^\(JobId=[0-9]*\).*\(JobName=[^ ]*\).*\(JobState=[A-Z_]*\).*\(Reason=[^ ]*\).*/\1 \2 \3 \4/p' >&2
  tail -n 20 "$work"/jobs/logs/*.out >&2 || true
  exit 1
fi

if ! cmp "$plain/metrics.csv" "$cluster/metrics.csv"; then
  echo "slurm.sh: the job array's metrics.csv differs from bench-splits':" >&2
  diff "$plain/metrics.csv" "$cluster/metrics.csv" | head -n 20 >&2
  exit 1
fi
echo "slurm.sh: metrics.csv of the job array equals bench-splits' ($(wc -l <"$plain/metrics.csv") lines)"
