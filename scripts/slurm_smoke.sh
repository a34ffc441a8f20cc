#!/bin/bash
# Preemption on a real one-node SLURM: `autoint reproduce --launcher slurm` job arrays with
# K = 1 and K = 2 processes per task (K = 2: `python -m autoint_cli.torchrun`, gloo on the CPU;
# the GPUs asked for are fake GPU gres). Each task is preempted at step GATE_STEP, must come
# back by itself, resume from its stop checkpoint and end with parameters bit-equal to an
# uninterrupted run.
#
# Deterministic, whatever the machine's speed: a gate (a sitecustomize.py on the tasks'
# PYTHONPATH, nothing in autoint changes) holds every process of a task after step GATE_STEP
# until that process gets its SIGTERM; the script signals a task once all its processes wait
# there, so every run stops at that step. A task that ends before it was preempted, or does
# not reach the gate in time, fails the smoke test at once, in one line.
#
# Needs root and Debian/Ubuntu (installs slurmctld, slurmd and munge with apt-get when
# missing); starts munged, slurmctld and slurmd with a private config under $SMOKE_DIR and
# stops them on exit. Tiny built-in runs, 1 thread per process: run it as
#   bash scripts/slurm_smoke.sh
# Preemptions: `scontrol requeue` (SIGTERM to every process, as preemption in REQUEUE mode;
# SLURM requeues the task), and for one task `scancel --batch --signal=USR1` (what
# --signal=B:USR1@120 sends before the time limit: the script stops and requeues itself).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
PYTHON=${PYTHON:-$REPO/.venv/bin/python}
SMOKE_DIR=${SMOKE_DIR:-$(mktemp -d /tmp/autoint-slurm-smoke.XXXXXX)}
mkdir -p "$SMOKE_DIR"/{etc,state,spool,log}
export SLURM_CONF=$SMOKE_DIR/etc/slurm.conf OMP_NUM_THREADS=1 COLUMNS=500
say() { echo "== $*"; }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
    || ! command -v munged >/dev/null; then
  say "installing slurmctld slurmd munge"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
    slurmctld slurmd munge >/dev/null
fi

host=$(hostname -s)
cat > "$SLURM_CONF" <<EOF
ClusterName=smoke
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$SMOKE_DIR/state
SlurmdSpoolDir=$SMOKE_DIR/spool
SlurmctldPidFile=$SMOKE_DIR/slurmctld.pid
SlurmdPidFile=$SMOKE_DIR/slurmd.pid
SlurmctldLogFile=$SMOKE_DIR/log/slurmctld.log
SlurmdLogFile=$SMOKE_DIR/log/slurmd.log
SlurmctldPort=${SMOKE_CTLD_PORT:-16817}
SlurmdPort=${SMOKE_SLURMD_PORT:-16818}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmdParameters=config_overrides
GresTypes=gpu
KillWait=60
ReturnToService=2
SchedulerType=sched/builtin
NodeName=$host CPUs=8 Boards=1 SocketsPerBoard=1 CoresPerSocket=8 ThreadsPerCore=1 RealMemory=4000 Gres=gpu:8 State=UNKNOWN
PartitionName=smoke Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
# fake GPUs: plain files standing in for device files, no detection; SLURM only counts them
mkdir -p "$SMOKE_DIR/dev" && touch "$SMOKE_DIR"/dev/fakegpu{0..7}
printf 'AutoDetect=off\nNodeName=%s Name=gpu File=%s/dev/fakegpu[0-7]\n' "$host" "$SMOKE_DIR" \
  > "$SMOKE_DIR/etc/gres.conf"

started_munge=""
cleanup() {
  set +e
  scancel --full --quiet --name=autoint-reproduce 2>/dev/null
  for _ in $(seq 60); do  # the tasks first: slurmd does not exit while a job step is left
    squeue -h 2>/dev/null | grep -q . || break
    sleep 1
  done
  local daemons=() pid
  for pid in "$SMOKE_DIR"/slurmctld.pid "$SMOKE_DIR"/slurmd.pid; do
    [ -f "$pid" ] && daemons+=("$(cat "$pid")")
  done
  [ -n "$started_munge" ] && daemons+=("$(cat /run/munge/munged.pid)")
  [ ${#daemons[@]} = 0 ] && return
  kill "${daemons[@]}" 2>/dev/null
  for _ in $(seq 30); do
    local alive=()
    for pid in "${daemons[@]}"; do kill -0 "$pid" 2>/dev/null && alive+=("$pid"); done
    [ ${#alive[@]} = 0 ] && return
    sleep 1
  done
  echo "== killing daemons that did not stop: ${alive[*]}" >&2
  kill -KILL "${alive[@]}" 2>/dev/null
}
trap cleanup EXIT

say "starting munged, slurmctld, slurmd ($SMOKE_DIR)"
mkdir -p /run/munge && chown munge:munge /run/munge
if ! munge -n >/dev/null 2>&1; then
  runuser -u munge -- munged && started_munge=1  # ours: stopped on exit
fi
slurmctld -i
slurmd
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -q idle && break
  sleep 1
done
sinfo
sinfo -h -o %T | grep -q idle || { tail -5 "$SMOKE_DIR/log/slurmctld.log"; exit 1; }

TINY=(
  --set train.steps=24 --set train.ckpt_every=4 --set train.keep_checkpoints=100
  --set train.val_every=0 --set train.log_every=1 --set train.threads=1
  --set train.rays_per_step=128 --set train.chunk=32 --set device=cpu
  --set data.builtin_size=10 --set data.builtin_views=4
  --set field.width=16 --set field.layers=2 --set field.sampler.width=16
  --set nerf.width=16 --set nerf.layers=2 --set nerf.skip=0
  --set nerf.samples=6 --set nerf.sampler.fine=6
)
SCENE=(--scenes builtin --parts table2 --methods nerf,autoint8)

# The gate: in each training process (the tasks' PYTHONPATH starts with $SMOKE_DIR/gate), the
# first time step GATE_STEP is trained, write GATE_DIR/<array job>_<task>.rank<rank> and wait
# there for this process's SIGTERM, passing it on to autoint's own handler: the run then
# stops at that step boundary, checkpoints and exits 143, as on any preemption.
# GATE_STEP: after the first periodic checkpoint (step 4), before the next (8); SMOKE_GATE_STEP=30
# (past train.steps) shows how a task that is never preempted fails
GATE_STEP=${SMOKE_GATE_STEP:-6}
mkdir -p "$SMOKE_DIR/gate" "$SMOKE_DIR/gate/waiting"
cat > "$SMOKE_DIR/gate/sitecustomize.py" <<'EOF'
import os
import signal
import sys
import time
from importlib.machinery import PathFinder

GATE_DIR, GATE_STEP = os.environ["SMOKE_GATE_DIR"], int(os.environ["SMOKE_GATE_STEP"])
WAIT_SECONDS = 900  # then train on: the smoke test reports the task as never preempted


def hold(trainer):
    task = f"{os.environ['SLURM_ARRAY_JOB_ID']}_{os.environ['SLURM_ARRAY_TASK_ID']}"
    marker = os.path.join(GATE_DIR, f"{task}.rank{os.environ.get('RANK', '0')}")
    previous = signal.getsignal(signal.SIGTERM)
    if os.path.exists(marker) or not callable(previous):
        return  # once per task; and only inside Trainer.fit (its stop handler)
    got = []

    def note(signum, frame):
        got.append(signum)
        previous(signum, frame)

    signal.signal(signal.SIGTERM, note)
    with open(marker, "w") as f:
        f.write(f"{trainer.step}\n")
    print(f"smoke gate: {task} rank {os.environ.get('RANK', '0')} holds at step {trainer.step}",
          file=sys.stderr, flush=True)
    deadline = time.monotonic() + WAIT_SECONDS
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    signal.signal(signal.SIGTERM, previous)


def patch(module):
    train_step = module.Trainer.train_step

    def gated_train_step(self):
        log = train_step(self)
        if self.step == GATE_STEP:
            hold(self)
        return log

    module.Trainer.train_step = gated_train_step


class GateFinder:  # patches the trainer module when it is imported, so startup stays light
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name != "autoint_cli.training.trainer":
            return None
        spec = PathFinder.find_spec(name, path, target)
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            patch(module)

        spec.loader.exec_module = exec_module
        return spec


sys.meta_path.insert(0, GateFinder)
EOF

jobs=()
for k in 1 2; do
  out=$SMOKE_DIR/k$k
  request=gpus-per-task
  [ "$k" = 2 ] && request=gres  # both ways of asking for GPUs
  "$PYTHON" -m autoint_cli reproduce "${SCENE[@]}" --out "$out" --launcher slurm \
    --gpus-per-task "$k" --gpu-request "$request" --cpus-per-task "$k" --time 30 "${TINY[@]}" \
    > "$SMOKE_DIR/submit-k$k.txt"
  grep -E '^#SBATCH' "$out/slurm/reproduce.sbatch" | sed "s/^/   k=$k: /"
  if [ "$k" -gt 1 ] && ! grep -q -- '-m autoint_cli.torchrun ' "$out/slurm/reproduce.sbatch"; then
    say "FAIL: $out/slurm/reproduce.sbatch does not launch with python -m autoint_cli.torchrun"
    exit 1
  fi
  job=$(SMOKE_GATE_DIR=$SMOKE_DIR/gate/waiting SMOKE_GATE_STEP=$GATE_STEP \
    PYTHONPATH=$SMOKE_DIR/gate${PYTHONPATH:+:$PYTHONPATH} \
    sbatch --parsable "$out/slurm/reproduce.sbatch")
  jobs+=("$job")
  say "K=$k: submitted array job $job ($out)"
done

job_state() {  # a job's state: PENDING, RUNNING, COMPLETED, FAILED, ... (gone: UNKNOWN)
  local state
  state=$(scontrol show job -o "$1" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -1)
  echo "${state#JobState=}"
}

# Each task, once all its K processes hold at the gate: preempted (requeue), task 0 of K=1 by
# the time-limit warning instead. A task that ends first fails the test.
declare -A preempted=()
n_tasks=$((2 * ${#jobs[@]}))
deadline=$((SECONDS + 900))
while [ "${#preempted[@]}" -lt "$n_tasks" ]; do
  for i in "${!jobs[@]}"; do
    k=$((i + 1))
    for t in 0 1; do
      id="${jobs[$i]}_$t"
      [ -z "${preempted[$id]:-}" ] || continue
      name="K=$k task $t ($id, log $SMOKE_DIR/k$k/slurm/logs/${id}.log)"
      state=$(job_state "$id")
      n_held=$(find "$SMOKE_DIR/gate/waiting" -name "$id.rank*" | wc -l)
      if [ "$state" = RUNNING ] && [ "$n_held" -eq "$k" ]; then
        if [ "$k" = 1 ] && [ "$t" = 0 ]; then
          say "$id holds at step $GATE_STEP: time-limit warning (scancel --batch --signal=USR1)"
          scancel --batch --signal=USR1 "$id"
        else
          say "$id holds at step $GATE_STEP: preempting it (scontrol requeue)"
          scontrol requeue "$id"
        fi
        preempted[$id]=1
      elif [ "$state" != PENDING ] && [ "$state" != RUNNING ] && [ "$state" != CONFIGURING ]; then
        say "FAIL: $name ended ($state) before it was preempted at step $GATE_STEP"
        exit 1
      elif [ $SECONDS -ge $deadline ]; then
        say "FAIL: $name did not hold at step $GATE_STEP in 900 s ($state, $n_held of $k processes)"
        exit 1
      fi
    done
  done
  sleep 0.5
done

say "waiting for every task to come back and finish"
# a requeued task waits for its BeginTime (SLURM delays requeued jobs): start it now
deadline=$((SECONDS + 900))
declare -A finished=()
while [ "${#finished[@]}" -lt "$n_tasks" ]; do
  for i in "${!jobs[@]}"; do
    for t in 0 1; do
      id="${jobs[$i]}_$t"
      [ -z "${finished[$id]:-}" ] || continue
      state=$(job_state "$id")
      case "$state" in
        COMPLETED) finished[$id]=1 ;;
        PENDING | RUNNING | CONFIGURING | REQUEUED | REQUEUE_HOLD | COMPLETING) ;;
        *)
          say "FAIL: K=$((i + 1)) task $t ($id) ended $state after its preemption, not COMPLETED" \
            "(log $SMOKE_DIR/k$((i + 1))/slurm/logs/$id.log)"
          exit 1
          ;;
      esac
    done
  done
  [ $SECONDS -lt $deadline ] || { squeue; say "FAIL: tasks not finished in 900 s"; exit 1; }
  for id in $(squeue -h -t PD -o "%i %r" -j "$(IFS=,; echo "${jobs[*]}")" | awk '$2 == "BeginTime" {print $1}'); do
    say "$id requeued, pending for its BeginTime: scontrol update StartTime=now"
    scontrol update jobid="$id" StartTime=now || true
  done
  sleep 2
done

say "uninterrupted references (1 process each)"
status=0
for method_line in 1 2; do
  line=$(sed -n "${method_line}p" "$SMOKE_DIR/k1/slurm/runs.txt")
  eval "set -- $line"
  shift
  "$PYTHON" -m autoint_cli train "$@" --run-dir "$SMOKE_DIR/ref$method_line" \
    > /dev/null 2> "$SMOKE_DIR/ref$method_line.log" || { cat "$SMOKE_DIR/ref$method_line.log"; exit 1; }
done

say "checks"
for i in "${!jobs[@]}"; do
  k=$((i + 1))
  for t in 0 1; do
    line=$(sed -n "$((t + 1))p" "$SMOKE_DIR/k$k/slurm/runs.txt")
    folder=${line%% *}
    log=$(ls "$SMOKE_DIR/k$k/slurm/logs/${jobs[$i]}_$t.log" 2>/dev/null \
      || ls "$SMOKE_DIR/k$k/slurm/logs/"*"_$t.log")
    "$PYTHON" - "$folder" "$SMOKE_DIR/ref$((t + 1))" "$log" "K=$k task $t" "$GATE_STEP" \
      <<'EOF' || status=1
import re, sys
from pathlib import Path
import torch
from autoint_cli.training.checkpoint import latest_checkpoint
folder, ref, log, name = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]
gate_step = int(sys.argv[5])
text = " ".join(log.read_text().split())
saved = [int(s) for s in re.findall(r"SIGTERM: saved checkpoint at step (\d+) in", text)]
resumed = [int(s) for s in re.findall(r"resuming \S+ at step (\d+)/", text)]
a = torch.load(latest_checkpoint(folder), weights_only=True)
b = torch.load(latest_checkpoint(ref), weights_only=True)
diff = max(float((a["model"][n] - b["model"][n]).abs().max()) for n in b["model"])
# no traceback anywhere: under K = 2 the launcher is autoint_cli.torchrun, which ends quietly
# where plain torchrun prints SignalException / ChildFailedError reports
noise = [w for w in ("Traceback", "SignalException", "ChildFailedError", "autoint: error")
         if w in text]
ok = (saved == resumed == [gate_step] and a["step"] == b["step"] == 24 and diff == 0
      and (folder / "reproduce.done").is_file() and not noise)
print(f"{name}: stopped at step {saved}, resumed at {resumed}, final step {a['step']}, "
      f"max |Δparam| vs uninterrupted = {diff:.3g}, done marker "
      f"{(folder / 'reproduce.done').is_file()}{', log has ' + ', '.join(noise) if noise else ''}"
      f": {'OK' if ok else 'FAIL'}")
sys.exit(0 if ok else 1)
EOF
  done
done
say "what each task said (its log, appended over its requeues)"
for i in "${!jobs[@]}"; do
  for f in "$SMOKE_DIR/k$((i + 1))/slurm/logs/"*.log; do
    echo "--- $f"
    grep -E "^task |smoke gate|saved checkpoint|resuming|trained .* to step|stopped by|error" "$f" \
      | cut -c1-160 || true
  done
done
[ "$status" = 0 ] && say "slurm smoke: PASS" || say "slurm smoke: FAIL"
exit "$status"
