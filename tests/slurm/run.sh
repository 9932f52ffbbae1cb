#!/usr/bin/env bash
# deploy/slurm/generate.sbatch on a real, one-node Slurm cluster started on this machine (Debian's
# slurm-wlm and munge; installed with apt-get if missing, as root). The script is submitted as an
# array of 3; one task is SIGKILLed mid-run and requeued with `scontrol requeue`; when all three are
# done, `dataset merge` + `dataset verify`, and the merged shards must equal a one-machine
# `facetwin generate` of the same seed and options byte for byte. The daemons (munged, slurmctld,
# slurmd) are stopped by their pids on exit, whatever the outcome.
#
# Run by scripts/test; alone: tests/slurm/run.sh (FACETWIN=path of the release binary, default the
# workspace's target/release/facetwin; KEEP=1 keeps the temporary folder). Prints SKIPPED (exit 0)
# only where Slurm cannot be installed or run here (not root, no apt-get, the install fails).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
t0=$SECONDS
say() { echo "[slurm test] $*"; }
skip() { say "SKIPPED: cannot install Slurm on this machine: $*"; exit 0; }

# The dataset: 240 samples in 12 shards of 20, so that each of the 3 parts has 4 shards to do (about
# 2 s of work for one core) and the killed task has some finished and some not; 64 px images, as the
# Rust tests use.
SAMPLES=240 SHARD_SIZE=20 SEED=7 NAME=tiny
EXTRA_ARGS="--shard-size $SHARD_SIZE --size 64"
PARTS=3
SHARDS=$(((SAMPLES + SHARD_SIZE - 1) / SHARD_SIZE))

if [ -z "${FACETWIN:-}" ]; then
  target="$(cd "$root" && cargo metadata --format-version 1 --no-deps \
    | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
  FACETWIN="$target/release/facetwin"
fi
[ -x "$FACETWIN" ] || { say "FAIL: no release binary at $FACETWIN (cargo build --release, or set FACETWIN)"; exit 1; }
FACETWIN="$(realpath "$FACETWIN")"

# --- Slurm and munge, installed if missing ------------------------------------------------------
have_slurm() { command -v slurmctld && command -v slurmd && command -v sbatch && command -v munged; } >/dev/null
if ! have_slurm; then
  [ "$(id -u)" = 0 ] || skip "slurm-wlm and munge are not installed, and installing them needs root"
  command -v apt-get >/dev/null || skip "slurm-wlm and munge are not installed, and there is no apt-get"
  say "installing slurm-wlm and munge (apt-get)"
  log="$(mktemp)"
  install() { DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends slurm-wlm munge; }
  if ! install >"$log" 2>&1; then
    apt-get update -q >>"$log" 2>&1 || true
    install >>"$log" 2>&1 || skip "apt-get install slurm-wlm munge failed: $(grep -E '^E:' "$log" | head -1)"
  fi
  rm -f "$log"
  have_slurm || skip "apt-get installed slurm-wlm and munge, but slurmctld/slurmd/sbatch/munged are not on PATH"
fi
[ "$(id -u)" = 0 ] || skip "slurmd runs jobs as their users and must run as root; this is not root"

# --- a private cluster: everything under one temporary folder, ports chosen free -----------------
work="$(mktemp -d "${TMPDIR:-/tmp}/facetwin-slurm.XXXXXX")"
chmod 755 "$work"
mkdir -p "$work/munge-key" "$work/munge" "$work/state" "$work/spool" "$work/log"
chmod 700 "$work/munge-key"
chmod 755 "$work/munge"
munge_sock="$work/munge/munge.socket"
export SLURM_CONF="$work/slurm.conf"
node="$(hostname -s)"
pids=() # munged, slurmctld, slurmd: stopped in reverse order
stepds_before=" $( (pgrep -x slurmstepd || true) | tr "\n" " ") "

dump_logs() {
  local f
  for f in "$work"/log/* "$work"/facetwin-generate-*.log; do
    [ -f "$f" ] || continue
    echo "----- ${f#"$work"/} (last 25 lines)"
    tail -n 25 "$f"
  done
}
cleanup() {
  local rc=$? p
  trap - EXIT
  # Jobs first (so that no slurmstepd or job outlives the daemons), then the daemons, newest first.
  if [ "${#pids[@]}" -ge 2 ] && kill -0 "${pids[1]}" 2>/dev/null; then
    scancel --quiet --full --partition=facetwin 2>/dev/null || true
    for _ in $(seq 1 100); do
      [ -z "$(squeue -h -t RUNNING,COMPLETING,SUSPENDED -o %A 2>/dev/null)" ] && break
      sleep 0.1
    done
  fi
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do kill -TERM "${pids[i]}" 2>/dev/null || true; done
  for p in "${pids[@]}"; do
    for _ in $(seq 1 100); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null || true
    wait "$p" 2>/dev/null || true
  done
  # What a job of ours might have left: processes naming our folder, and slurmstepds that were not
  # running before we started.
  for p in $(pgrep -f -- "$work" || true); do
    [ "$p" = "$$" ] || { say "stopping leftover $(ps -o args= -p "$p" | cut -c1-100)"; kill -KILL "$p" 2>/dev/null || true; }
  done
  new_stepds() {
    local p
    for p in $(pgrep -x slurmstepd || true); do
      [[ "$stepds_before" == *" $p "* ]] || [[ "$(ps -o stat= -p "$p")" == Z* ]] || echo "$p"
    done
  }
  for _ in $(seq 1 30); do [ -z "$(new_stepds)" ] && break; sleep 0.1; done
  for p in $(new_stepds); do say "stopping leftover slurmstepd $p"; kill -KILL "$p" 2>/dev/null || true; done
  if [ "$rc" != 0 ]; then
    dump_logs
    say "FAIL (after $((SECONDS - t0)) s); the cluster's files are kept in $work"
  elif [ "${KEEP:-0}" = 1 ]; then
    say "kept $work"
  else
    rm -rf "$work"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
fail() { say "FAIL: $*"; exit 1; }

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
ctld_port="$(free_port)"
slurmd_port="$(free_port)"
[ "$ctld_port" != "$slurmd_port" ] || slurmd_port="$(free_port)"

# munge: a fresh key; --force lets it run as root.
dd if=/dev/urandom of="$work/munge-key/munge.key" bs=1024 count=1 status=none
chmod 400 "$work/munge-key/munge.key"
munged --foreground --force --socket="$munge_sock" --key-file="$work/munge-key/munge.key" \
  --pid-file="$work/munge/munged.pid" --seed-file="$work/munge/munged.seed" \
  --log-file="$work/log/munged.log" >>"$work/log/munged.log" 2>&1 &
pids+=($!)
for _ in $(seq 1 100); do [ -S "$munge_sock" ] && break; sleep 0.1; done
echo check | munge --socket="$munge_sock" | unmunge --socket="$munge_sock" >/dev/null || fail "munged does not work"

# The node's real shape, as slurmd sees it (CPUs, sockets, cores, memory).
shape="$(slurmd -C | head -1 | sed -E 's/^NodeName=[^ ]+ //')"
cat >"$SLURM_CONF" <<EOF
ClusterName=facetwin-test
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$munge_sock
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
# No cgroups in a container: processes tracked by parentage, no task binding, CPUs as the resource.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
SwitchType=switch/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MailProg=/bin/true
ReturnToService=2
KillWait=5
MinJobAge=3600
NodeName=$node NodeAddr=127.0.0.1 $shape State=UNKNOWN
PartitionName=facetwin Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -D -f "$SLURM_CONF" >>"$work/log/slurmctld.stderr" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" -N "$node" >>"$work/log/slurmd.stderr" 2>&1 &
pids+=($!)
state=""
for _ in $(seq 1 300); do
  state="$(sinfo -h -n "$node" -o %T 2>/dev/null || true)"
  [ "$state" = idle ] && break
  for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null || fail "a daemon exited at start (pid $p)"; done
  sleep 0.1
done
[ "$state" = idle ] || fail "the node did not come up idle (state: ${state:-none})"
say "cluster up in $((SECONDS - t0)) s: $node, $shape"

# --- the array job ------------------------------------------------------------------------------
# Each task: 1 CPU (2 tasks at a time on 2 cores, the third waits), 1 GB; the rest as in the script.
data="$work/datasets"
mkdir -p "$data"
cd "$work"
export FACETWIN DATA="$data" NAME SAMPLES SEED EXTRA_ARGS
job="$(sbatch --parsable --array=0-$((PARTS - 1)) --cpus-per-task=1 --mem=1G --time=00:10:00 \
  "$root/deploy/slurm/generate.sbatch")"
say "submitted array job $job"
task_state() { squeue -h -t all -j "$1" -o %T 2>/dev/null | head -1; }

# Kill task 1 once its first shard (shard 1) is finished, in whatever it is doing.
victim="${job}_1"
part1="$data/$NAME.part-001"
killed=""
for _ in $(seq 1 1200); do
  if grep -qs 'shard-000001.mcap' "$part1/manifest.json"; then
    killed="$(pgrep -f -- "generate .*--out $part1( |$)" || true)"
    [ -n "$killed" ] && kill -KILL $killed
    break
  fi
  case "$(task_state "$victim")" in COMPLETED | FAILED | CANCELLED | TIMEOUT) break ;; esac
  sleep 0.05
done
[ -n "$killed" ] || fail "could not catch task $victim mid-run (state $(task_state "$victim"))"
done_before="$(grep -o 'shard-0000[0-9][0-9].mcap' "$part1/manifest.json" | sort -u | wc -l)"
[ "$done_before" -lt $((SHARDS / PARTS)) ] || fail "task $victim had finished its part before the kill"
for _ in $(seq 1 300); do
  [ "$(task_state "$victim")" = FAILED ] && break
  sleep 0.1
done
[ "$(task_state "$victim")" = FAILED ] || fail "killed task $victim is $(task_state "$victim"), not FAILED"
say "killed task $victim (pid $killed) with $done_before of its $((SHARDS / PARTS)) shards finished; it FAILED; requeued"
scontrol requeue "$victim"
# A requeued job may not start before a delay (BeginTime, 2 min here); start it as soon as it can.
scontrol update JobId="$victim" StartTime=now

deadline=$((SECONDS + 300))
while :; do
  states="$(squeue -h -t all -j "$job" -o %T | sort | uniq -c | tr -s ' \n' '  ')"
  n_done="$(squeue -h -t all -j "$job" -o %T | grep -c '^COMPLETED$' || true)"
  [ "$n_done" = "$PARTS" ] && break
  squeue -h -t all -j "$job" -o %T | grep -qE 'FAILED|CANCELLED|TIMEOUT|OUT_OF_MEMORY|NODE_FAIL' \
    && fail "a task did not complete: $states"
  [ "$SECONDS" -lt "$deadline" ] || fail "tasks not done after 300 s: $states"
  sleep 0.5
done
restarts="$(scontrol show job "$victim" | grep -o 'Restarts=[0-9]*')"
say "all $PARTS tasks COMPLETED after $((SECONDS - t0)) s ($victim: $restarts)"
[ "$restarts" = Restarts=1 ] || fail "task $victim: $restarts, expected Restarts=1"
log1="$work/facetwin-generate-${job}_1.log"
grep -q 'attempt 2' "$log1" && grep -q 'resuming' "$log1" \
  || { cat "$log1"; fail "the requeued task's log does not show a second attempt that resumed"; }

# --- merge, verify, and compare with one machine -------------------------------------------------
parts=()
for ((k = 0; k < PARTS; k++)); do parts+=("$data/$NAME.part-$(printf %03d "$k")"); done
"$FACETWIN" dataset merge --out "$data/$NAME" "${parts[@]}" >"$work/log/merge.log" 2>&1 \
  || { cat "$work/log/merge.log"; fail "dataset merge failed"; }
"$FACETWIN" dataset verify "$data/$NAME" >"$work/log/verify.log" 2>&1 \
  || { cat "$work/log/verify.log"; fail "dataset verify of the merge failed"; }
# shellcheck disable=SC2086 # EXTRA_ARGS are words
"$FACETWIN" generate --samples "$SAMPLES" --seed "$SEED" --out "$work/whole" $EXTRA_ARGS \
  >"$work/log/whole.log" 2>&1 || { cat "$work/log/whole.log"; fail "the one-machine generate failed"; }
list() { (cd "$1" && ls -- *.mcap); }
[ "$(list "$data/$NAME")" = "$(list "$work/whole")" ] \
  || fail "merged shards $(list "$data/$NAME" | tr '\n' ' ') != one machine's $(list "$work/whole" | tr '\n' ' ')"
n=0
for f in $(list "$work/whole"); do
  cmp -s "$data/$NAME/$f" "$work/whole/$f" || fail "$f differs between the merge and one machine"
  n=$((n + 1))
done
[ "$n" = "$SHARDS" ] || fail "expected $SHARDS shards, found $n"
cmp -s "$data/$NAME/manifest.json" "$work/whole/manifest.json" \
  || fail "manifest.json differs between the merge and one machine"
say "PASS: $PARTS-task Slurm array with a killed and requeued task merges into the one-machine dataset, $n shards and the manifest byte for byte ($((SECONDS - t0)) s)"
