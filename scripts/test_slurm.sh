#!/usr/bin/env bash
# `texavatars batch` on a real Slurm: provisions Debian's slurm-wlm and munge (when missing and
# allowed, as scripts/provision.sh does), starts a one-node cluster on localhost with its own
# configuration, munge key and ports in a temporary directory, plans a two-job array of tiny
# trainings and submits it; preempts task 0 with `scancel --signal=TERM --full` once it has
# checkpointed, requeues it, and checks that both jobs finish with the expected checkpoints,
# that task 0 resumed (every iteration logged once, two attempts), that a requeued finished task
# exits at once, and that `batch collect` tables both; then that a job longer than its time limit
# is stopped by Slurm's `--signal` with a checkpoint instead of being killed. Every daemon it started is stopped on exit, pass or fail.
#
# Where Slurm cannot be installed or started, prints SKIPPED with the reason and exits 0:
# visible in the suite's output, never a silent pass. TEXAVATARS_SLURM_REQUIRED=1 makes that a
# failure instead.
set -euo pipefail
cd "$(dirname "$0")/.."

skip() {
    echo "=================================================================" >&2
    echo "SKIPPED: the Slurm batch test: $*" >&2
    echo "=================================================================" >&2
    [ "${TEXAVATARS_SLURM_REQUIRED:-0}" = 1 ] && exit 1
    exit 0
}

missing=()
for tool in slurmctld:slurmctld slurmd:slurmd sbatch:slurm-client munged:munge; do
    command -v "${tool%%:*}" >/dev/null 2>&1 || [ -x "/usr/sbin/${tool%%:*}" ] || missing+=("${tool##*:}")
done
if [ "${#missing[@]}" -gt 0 ]; then
    if ! command -v apt-get >/dev/null; then
        skip "no Slurm here (${missing[*]}) and no apt-get to install slurm-wlm and munge"
    elif [ "${TEXAVATARS_NO_INSTALL:-0}" = 1 ]; then
        skip "TEXAVATARS_NO_INSTALL=1 and Slurm is missing; run: sudo apt-get install -y slurm-wlm munge"
    fi
    if [ "$(id -u)" = 0 ]; then
        sudo=()
    elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then
        sudo=(sudo)
    else
        skip "Slurm is missing and this user cannot install packages; run: sudo apt-get install -y slurm-wlm munge"
    fi
    echo "installing slurm-wlm munge ..."
    if ! { "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q \
        && "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge; }; then
        skip "apt-get could not install slurm-wlm and munge"
    fi
fi
export PATH="$PATH:/usr/sbin:/sbin"

export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
# The binary as the workspace's test pass builds it (batch_cli's own `texavatars`): `cargo build -p
# texavatars-cli` would select other features and rebuild the engine and the CLI's dependencies.
cargo test --release -q --workspace --test batch_cli --no-run
bin="$CARGO_TARGET_DIR/release/texavatars"
export TEXAVATARS_DEVICE="${TEXAVATARS_DEVICE:-llvmpipe}" TEXAVATARS_VALIDATION=1

root="$(mktemp -d /tmp/texavatars-slurm.XXXXXX)"
cleanup() {
    local rc=$?
    if [ -f "$root/slurm.conf" ]; then
        SLURM_CONF="$root/slurm.conf" scancel --signal=KILL --full "--name=slurm-test" 2>/dev/null || true
    fi
    # Tasks outlive a killed slurmd; none may outlive the test.
    pkill -KILL -f "batch run $root/batch" 2>/dev/null || true
    for pidfile in "$root/slurmd.pid" "$root/slurmctld.pid" "$root/munge/munged.pid"; do
        [ -f "$pidfile" ] && kill "$(cat "$pidfile")" 2>/dev/null || true
    done
    for _ in $(seq 1 50); do
        alive=0
        for pidfile in "$root/slurmd.pid" "$root/slurmctld.pid" "$root/munge/munged.pid"; do
            [ -f "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null && alive=1
        done
        [ "$alive" = 0 ] && break
        sleep 0.2
    done
    if [ "$rc" != 0 ]; then
        echo "== the Slurm test failed; its daemons' logs and the batch's task logs:" >&2
        tail -n 40 "$root"/log/*.log "$root"/batch/logs/*.log 2>/dev/null >&2 || true
    fi
    rm -rf "$root"
    exit "$rc"
}
trap cleanup EXIT

# munge: its own key and socket, so it neither needs nor disturbs a system munged.
# munged wants its socket's directories searchable by all, its key readable by it alone.
chmod 755 "$root"
mkdir -p "$root/munge" "$root/key" "$root/state" "$root/spool" "$root/log"
chmod 700 "$root/key"
head -c 1024 /dev/urandom >"$root/key/munge.key"
chmod 600 "$root/key/munge.key"
munged --key-file="$root/key/munge.key" --socket="$root/munge/munge.sock" --pid-file="$root/munge/munged.pid" \
    --log-file="$root/log/munged.log" --seed-file="$root/key/seed" || skip "munged would not start"

node="$(hostname -s)"
user="$(id -un)"
port=$((20000 + RANDOM % 20000))
memory=$(($(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo) / 2))
cat >"$root/slurm.conf" <<EOF
ClusterName=texavatars-test
SlurmctldHost=$node(127.0.0.1)
SlurmUser=$user
SlurmdUser=$user
SlurmctldPort=$port
SlurmdPort=$((port + 1))
AuthType=auth/munge
AuthInfo=socket=$root/munge/munge.sock
CredType=cred/munge
StateSaveLocation=$root/state
SlurmdSpoolDir=$root/spool
SlurmctldPidFile=$root/slurmctld.pid
SlurmdPidFile=$root/slurmd.pid
SlurmctldLogFile=$root/log/slurmctld.log
SlurmdLogFile=$root/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
ReturnToService=2
MpiDefault=none
SwitchType=switch/none
KillWait=60
NodeName=$node NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=$memory State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$root/slurm.conf"
slurmctld -i || skip "slurmctld would not start: $(tail -n 3 "$root/log/slurmctld.log" 2>/dev/null)"
slurmd || skip "slurmd would not start: $(tail -n 3 "$root/log/slurmd.log" 2>/dev/null)"
for i in $(seq 1 60); do
    sinfo -h -o '%T' 2>/dev/null | grep -q idle && break
    [ "$i" = 60 ] && skip "the node did not come up: $(sinfo 2>&1 | tail -n 2)"
    sleep 0.5
done
echo "== Slurm $(sinfo -V | awk '{print $2}'): one node ($node, $(nproc) CPUs), ports $port-$((port + 1)), in $root"

fail() {
    echo "FAILED: $*" >&2
    exit 1
}
wait_until() { # wait_until SECONDS WHAT COMMAND...
    local limit=$1 what=$2
    shift 2
    for _ in $(seq 1 $((limit * 2))); do
        "$@" && return 0
        sleep 0.5
    done
    fail "$what: not within $limit s"
}
json() { # json FILE PYTHON-EXPRESSION-ON-d
    python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print($2)" "$1"
}

"$bin" generate --out "$root/data" --size 40x48 --frames 3 --free-frames 2 --ssaa 2 --texture-size 128 >/dev/null 2>&1
cat >"$root/manifest.toml" <<EOF
name = "slurm-test"
[slurm]
gpus = 0
cpus = 1
mem = "2G"
time = "00:20:00"
signal_seconds = 60
[defaults]
preset = "small"
checkpoint_every = 5
log_every = 1
eval_views = 1
lpips_views = 0
[[job]]
name = "preempted"
data = "data"
iterations = 40
[[job]]
name = "straight"
data = "data"
iterations = 10
EOF
"$bin" batch plan --manifest "$root/manifest.toml" --out "$root/batch"
batch="$root/batch"
grep -q -- '--mem=2G' "$batch/submit.sbatch" || fail "submit.sbatch lacks --mem"
array=$(sbatch --parsable "$batch/submit.sbatch")
array=${array%%;*}
echo "submitted array job $array"

run0="$batch/jobs/preempted/run"
wait_until 300 "task 0's first checkpoint" test -f "$run0/checkpoint.bin"
scancel --signal=TERM --full "${array}_0"
stopped() { [ -f "$batch/jobs/preempted/state.json" ] && [ "$(json "$batch/jobs/preempted/state.json" 'd["state"]')" = stopped ]; }
wait_until 120 "task 0 stopping with a checkpoint" stopped
gone() { ! squeue -h -j "${array}_0" -o %T 2>/dev/null | grep -q RUNNING; }
wait_until 60 "task 0 leaving the node" gone
at=$(json "$batch/jobs/preempted/state.json" 'd["iteration"]')
[ "$at" -ge 5 ] && [ "$at" -lt 40 ] || fail "task 0 stopped at iteration $at"
"$bin" batch status "$batch" | tee "$root/status.txt"
grep -E '^preempted +stopped' "$root/status.txt" >/dev/null || fail "status does not show task 0 stopped"
echo "== task 0 stopped at iteration $at; requeueing it"

# Slurm refuses the requeue of a task still completing, and `squeue` lists the array as empty in
# between: requeue until it shows the task again, so a wait for the array to drain cannot pass
# before the task ran again.
requeued() { # requeued TASK
    squeue -h -j "${array}_$1" -o %T 2>/dev/null | grep -qE 'PENDING|CONFIGURING|RUNNING' && return 0
    scontrol requeue "${array}_$1" 2>/dev/null || true
    return 1
}
wait_until 60 "Slurm taking task 0's requeue" requeued 0
# A requeued job waits out a begin-time delay (about two minutes); the test need not.
scontrol update "JobId=${array}_0" StartTime=now
done_all() { [ -z "$(squeue -h -j "$array" -o %i 2>/dev/null)" ]; }
wait_until 600 "both tasks finishing" done_all

"$bin" batch status "$batch" --json >"$root/status.json"
"$bin" batch status "$batch"
for job in 0 1; do
    [ "$(json "$root/status.json" "d[$job]['status']")" = finished ] || fail "job $job is not finished"
done
[ "$(json "$batch/jobs/preempted/state.json" 'd["attempt"]')" = 2 ] || fail "task 0 did not run twice"
[ "$(json "$batch/jobs/straight/state.json" 'd["attempt"]')" = 1 ] || fail "task 1 ran more than once"
python3 - "$run0/loss.csv" <<'EOF' || fail "task 0's loss.csv does not log iterations 1..40 once each"
import sys
rows = [int(l.split(",")[0]) for l in open(sys.argv[1]).read().splitlines()[1:]]
sys.exit(rows != list(range(1, 41)))
EOF
for run in "$run0:40" "$batch/jobs/straight/run:10"; do
    dir=${run%:*}
    want=${run##*:}
    for f in checkpoint.bin summary.json eval_novel_view.json eval_novel_expression.json; do
        [ -f "$dir/$f" ] || fail "$dir/$f missing"
    done
    [ "$(json "$dir/summary.json" 'd["iterations"]')" = "$want" ] || fail "$dir trained the wrong length"
    [ "$(json "$dir/eval_novel_view.json" 'd["iteration"]')" = "$want" ] \
        || fail "$dir/checkpoint.bin is not at iteration $want"
done
log0=$(ls "$batch"/logs/slurm-test_"${array}"_0.log)
grep -q "restart 1" "$log0" || fail "task 0's log shows no second attempt"
grep -q "resuming .* at iteration $at" "$log0" || fail "task 0 did not resume from iteration $at"
if grep -h "vulkan: \[" "$batch"/logs/*.log; then fail "validation messages in the task logs"; fi

# A finished task that is requeued (or resubmitted) exits at once and changes nothing.
summary=$(sha256sum "$batch/jobs/straight/run/summary.json")
wait_until 60 "Slurm taking task 1's requeue" requeued 1
scontrol update "JobId=${array}_1" StartTime=now
wait_until 120 "the requeued finished task" done_all
grep -q "straight: already finished" "$batch"/logs/slurm-test_"${array}"_1.log || fail "the finished task ran again"
[ "$(sha256sum "$batch/jobs/straight/run/summary.json")" = "$summary" ] || fail "the finished run was rewritten"
[ "$(json "$batch/jobs/straight/state.json" 'd["attempt"]')" = 1 ] || fail "the finished task counted an attempt"

"$bin" batch collect "$batch" >"$root/results.md"
cat "$root/results.md"
grep -q '^| preempted | 40 |' "$root/results.md" && grep -q '^| straight | 10 |' "$root/results.md" \
    || fail "the collected table lacks a job"
[ "$(json "$batch/results.json" 'len(d["finished"])')" = 2 ] || fail "results.json lacks a job"

# The time limit: `--signal=B:TERM@S` reaches the task itself (the script execs it) S seconds
# before `--time`, give or take Slurm's event resolution (up to a minute early), so a run longer
# than its time limit stops with a checkpoint instead of being killed.
cat >"$root/timed.toml" <<EOF
name = "slurm-test"
[slurm]
gpus = 0
time = "00:01:00"
signal_seconds = 45
[[job]]
name = "timed"
data = "data"
preset = "small"
iterations = 100000
checkpoint_every = 0
log_every = 1
eval_views = 1
lpips_views = 0
EOF
"$bin" batch plan --manifest "$root/timed.toml" --out "$root/timed"
grep -q -- '--signal=B:TERM@45' "$root/timed/submit.sbatch" || fail "submit.sbatch lacks --signal"
grep -q -- '--time=00:01:00' "$root/timed/submit.sbatch" || fail "submit.sbatch lacks --time"
timed=$(sbatch --parsable "$root/timed/submit.sbatch")
timed=${timed%%;*}
timed_done() { [ -z "$(squeue -h -j "$timed" -o %i 2>/dev/null)" ]; }
wait_until 150 "the time-limited task ending" timed_done
state="$root/timed/jobs/timed/state.json"
[ -f "$state" ] && [ "$(json "$state" 'd["state"]')" = stopped ] || fail "the time-limited task did not stop itself"
stopped_at=$(json "$state" 'd["iteration"]')
[ -f "$root/timed/jobs/timed/run/checkpoint.bin" ] || fail "the time-limited task wrote no checkpoint"
[ "$(tail -n 1 "$root/timed/jobs/timed/run/loss.csv" | cut -d, -f1)" = "$stopped_at" ] \
    || fail "the time-limited task's loss.csv does not end at its checkpoint"
echo "== the time limit's signal stopped a 100,000-iteration task at iteration $stopped_at with a checkpoint"
echo "== the Slurm batch test passed: task 0 preempted at iteration $at, requeued, resumed and finished"
