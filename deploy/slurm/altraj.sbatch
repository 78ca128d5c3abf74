#!/bin/bash
# altraj on Slurm, one homogeneous allocation.
#
#   sbatch deploy/slurm/altraj.sbatch                       # the defaults below
#   sbatch --nodes=4 --export=ALL,ALTRAJ_STUDY=ascent2,ALTRAJ_CONFIG=ascent.toml \
#          deploy/slurm/altraj.sbatch
#
# What it does (docs/cluster.md explains the why):
#   1. starts `altraj orchestrator` (embedded Zenoh router) as a one-task step
#      on the first node of the allocation, listening on that node's address;
#   2. starts one `altraj worker` per CFD job slot over the whole allocation,
#      all connecting to tcp/<first node>:<port>;
#   3. waits for the orchestrator to finish the study (or, near the time limit,
#      asks it to stop: it collects the jobs in flight and exits);
#   4. sends SIGTERM to the workers (a worker finishes its current job, then
#      exits), waits a grace period, and cancels whatever is left.
# The study store (FILE.h5 + FILE.h5.journal + FILE.h5.iterations/) is written in the submission
# directory. Submitting the same script again resumes the study (--resume is
# added when the store exists), so a study longer than the partition's time
# limit is a chain of jobs (sbatch --dependency=afterany:JOBID ...).
#
# Worker slots: one worker process per CFD job, a CFD job uses
# ALTRAJ_CORES_PER_JOB cores (default: --cpus-per-task). Ask for whole slots:
# --ntasks-per-node = cores per node / cores per CFD job, --cpus-per-task =
# cores per CFD job. Inside its slot the adapter's command may use mpirun
# (docs/cluster.md, "Cores and workers").
#
# ---- resources: edit these, or override them on the sbatch command line -----
#SBATCH --job-name=altraj
#SBATCH --nodes=2
#   worker slots per node = cores per node / cores per CFD job (here 32 / 4)
#SBATCH --ntasks-per-node=8
#   cores of one CFD job (= ALTRAJ_CORES_PER_JOB)
#SBATCH --cpus-per-task=4
#SBATCH --time=24:00:00
#   10 minutes before the time limit Slurm sends SIGUSR1 to this script (B: =
#   the batch shell only); we then stop the study cleanly, so that the next job
#   resumes it. Make it longer than one CFD job if you can: the jobs in flight
#   are collected before the orchestrator exits.
#SBATCH --signal=B:USR1@600
#SBATCH --output=altraj-%j.out
#
# ---- study settings: environment variables (sbatch --export=ALL,NAME=VALUE) --
#   ALTRAJ_STUDY           study name, key prefix altraj/<study>/ (default: altraj)
#   ALTRAJ_CONFIG          study TOML (default: the built-in example ascent)
#   ALTRAJ_OUT             store (default: $SLURM_SUBMIT_DIR/$ALTRAJ_STUDY.h5)
#   ALTRAJ_RESUME          auto (default: resume if the store exists) | yes | no
#   ALTRAJ_REFERENCE       passed as --reference (auto | FILE.h5), optional
#   ALTRAJ_PORT            Zenoh port of the orchestrator (default: 20000 +
#                          job id mod 20000, so two studies on one node differ)
#   ALTRAJ_PROTOCOL        tcp (default) or tls (certificates in the *_ARGS below)
#   ALTRAJ_HOST            address the workers use to reach the first node
#                          (default: what the node name resolves to)
#   ALTRAJ_ADAPTER         worker adapter (default: representative)
#   ALTRAJ_ADAPTER_CONFIG  TOML with the adapter's [adapter] table (optional)
#   ALTRAJ_COST            --cost for the representative adapter (optional)
#   ALTRAJ_CORES_PER_JOB   cores per CFD job (default: $SLURM_CPUS_PER_TASK or 1)
#   ALTRAJ_WORKERS_PER_NODE  worker processes per node (default: the CPUs
#                          Slurm gave us on a node / ALTRAJ_CORES_PER_JOB)
#   ALTRAJ_STOP_GRACE      seconds the workers get after SIGTERM (default 120)
#   ALTRAJ_ORCHESTRATOR_ARGS, ALTRAJ_WORKER_ARGS  extra options, split on
#                          blanks (e.g. "--lease 7200" or "--tls-ca ca.pem")
#   ALTRAJ                 the altraj executable (default: altraj on PATH;
#                          activate the venv before sbatch, the environment is
#                          exported to the job)
#   ALTRAJ_DRY_RUN=1       print the two step command lines and exit
set -euo pipefail

: "${SLURM_JOB_ID:?run this script with sbatch}"
submit_dir=${SLURM_SUBMIT_DIR:-$PWD}
cd "$submit_dir"

altraj=${ALTRAJ:-altraj}
study=${ALTRAJ_STUDY:-altraj}
out=${ALTRAJ_OUT:-$submit_dir/$study.h5}
port=${ALTRAJ_PORT:-$((20000 + SLURM_JOB_ID % 20000))}
grace=${ALTRAJ_STOP_GRACE:-120}

# ---- where the orchestrator runs and how workers reach it ---------------------
# The batch script itself runs on the first node of the allocation; the
# orchestrator goes there too, as its own step, so that it is accounted,
# signalled and cleaned up by Slurm like any step.
head_node=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
# Workers need an address, not a name they might resolve differently: take the
# first IPv4 address of the node name (override with ALTRAJ_HOST, e.g. the
# address of the node on the high-speed network). Listening on that address
# only, not 0.0.0.0, keeps the router off the other interfaces.
host=${ALTRAJ_HOST:-$(getent ahostsv4 "$head_node" | awk 'NR == 1 { print $1 }')}
host=${host:-$head_node}
# tls: pass the certificates in ALTRAJ_*_ARGS (docs/cluster.md, "TLS")
proto=${ALTRAJ_PROTOCOL:-tcp}
listen="$proto/$host:$port"
connect="$proto/$host:$port"

# ---- worker slots ------------------------------------------------------------
# One worker process per CFD job slot. SLURM_CPUS_ON_NODE is what Slurm gave
# this job on the first node (CPUs in Slurm's sense: hardware threads when the
# nodes are configured with ThreadsPerCore > 1); nodes are assumed alike, set
# ALTRAJ_WORKERS_PER_NODE otherwise.
cores_per_job=${ALTRAJ_CORES_PER_JOB:-${SLURM_CPUS_PER_TASK:-1}}
cpus_on_node=${SLURM_CPUS_ON_NODE:-$cores_per_job}
workers_per_node=${ALTRAJ_WORKERS_PER_NODE:-$((cpus_on_node / cores_per_job))}
if ((workers_per_node < 1)); then
    echo "altraj.sbatch: $cpus_on_node CPUs per node cannot hold a $cores_per_job-core CFD job" >&2
    exit 2
fi
nodes=${SLURM_JOB_NUM_NODES:-1}
workers=$((workers_per_node * nodes))

# ---- the two command lines ---------------------------------------------------
resume=()
case ${ALTRAJ_RESUME:-auto} in
    yes) resume=(--resume) ;;
    no) ;;
    auto) if [[ -e $out ]]; then resume=(--resume); fi ;;
    *) echo "altraj.sbatch: ALTRAJ_RESUME must be auto, yes or no" >&2; exit 2 ;;
esac
orch_args=()
[[ -n ${ALTRAJ_CONFIG:-} && ${#resume[@]} -eq 0 ]] && orch_args+=(--config "$ALTRAJ_CONFIG")
[[ -n ${ALTRAJ_REFERENCE:-} ]] && orch_args+=(--reference "$ALTRAJ_REFERENCE")
read -r -a extra <<<"${ALTRAJ_ORCHESTRATOR_ARGS:-}"
orch_args+=("${extra[@]}")
# --json: the summary goes to stdout (captured in $summary), progress to stderr.
orch_cmd=("$altraj" orchestrator --study "$study" --out "$out" --listen "$listen"
    "${resume[@]}" --json "${orch_args[@]}")

worker_args=(--adapter "${ALTRAJ_ADAPTER:-representative}")
[[ -n ${ALTRAJ_ADAPTER_CONFIG:-} ]] && worker_args+=(--adapter-config "$ALTRAJ_ADAPTER_CONFIG")
[[ -n ${ALTRAJ_COST:-} ]] && worker_args+=(--cost "$ALTRAJ_COST")
read -r -a extra <<<"${ALTRAJ_WORKER_ARGS:-}"
worker_args+=("${extra[@]}")
worker_cmd=("$altraj" worker --connect "$connect" --study "$study" "${worker_args[@]}")

if [[ ${ALTRAJ_DRY_RUN:-0} == 1 ]]; then
    echo "workers=$workers workers_per_node=$workers_per_node cores_per_job=$cores_per_job"
    printf '%q ' "${orch_cmd[@]}"; echo
    printf '%q ' "${worker_cmd[@]}"; echo
    exit 0
fi

# ---- helpers -----------------------------------------------------------------
# Signals go through scancel --signal to a step, never to the srun process: an
# srun that gets SIGTERM terminates its step (SIGTERM, then SIGKILL after
# KillWait), which would kill a CFD job mid-run; scancel --signal only
# delivers the signal.
step_id() { # JOBID.STEP of this job's step named $1, empty if there is none
    squeue --noheader --steps --jobs="$SLURM_JOB_ID" --format='%i %j' 2>/dev/null |
        awk -v name="$1" '$2 == name { print $1; exit }'
}
signal_step() { # signal_step SIGNAL STEP_NAME
    local id
    id=$(step_id "$2")
    if [[ -n $id ]]; then scancel --signal="$1" "$id" || true; fi
}
wait_for() { # wait_for PID SECONDS: 0 once PID has exited, 1 on timeout
    local pid=$1 deadline=$((SECONDS + $2))
    while kill -0 "$pid" 2>/dev/null; do
        ((SECONDS < deadline)) || return 1
        sleep 1
    done
}

echo "altraj: study $study, orchestrator on $head_node ($listen), $workers workers" \
    "($workers_per_node per node x $nodes nodes, $cores_per_job cores each), store $out"

# ---- 1. the orchestrator -------------------------------------------------------
# --overlap: the orchestrator shares CPUs and memory with the worker step
# instead of taking a slot of its own: it is idle while the CFD runs and refits
# its GPs between results (the heterogeneous variant gives it its own core).
summary="${out%.h5}.$SLURM_JOB_ID.json"
srun --nodes=1 --ntasks=1 --cpus-per-task=1 --overlap -w "$head_node" \
    --job-name=altraj-orchestrator "${orch_cmd[@]}" >"$summary" &
orch_pid=$!

# ---- 2. the workers --------------------------------------------------------------
# One task per CFD slot, --cpus-per-task cores each (srun does not inherit
# --cpus-per-task from sbatch since Slurm 22.05, hence explicit). Workers wait
# for the router (Zenoh connect timeout -1), so the start order does not matter.
srun --nodes="$nodes" --ntasks="$workers" --ntasks-per-node="$workers_per_node" \
    --cpus-per-task="$cores_per_job" --kill-on-bad-exit=0 \
    --job-name=altraj-workers "${worker_cmd[@]}" &
workers_pid=$!

# ---- 3. wait for the study -------------------------------------------------------
# Near the time limit (SIGUSR1, see --signal) or on scancel --signal=USR1 --batch:
# ask the orchestrator to stop. It stops handing out jobs, waits for the jobs
# in flight, writes the store and exits, and we carry on below.
# shellcheck disable=SC2317  # called by the trap
on_time_limit() {
    echo "altraj: time limit near: stopping the study (resume it with the same script)"
    signal_step TERM altraj-orchestrator
}
trap on_time_limit USR1
orch_status=0
while kill -0 "$orch_pid" 2>/dev/null; do
    # wait returns early (status > 128) when a trapped signal arrives
    if wait "$orch_pid"; then orch_status=0; else orch_status=$?; fi
done
trap - USR1
echo "altraj: orchestrator exited with status $orch_status"
cat "$summary" 2>/dev/null || true

# ---- 4. stop the workers ---------------------------------------------------------
# SIGTERM: a worker finishes its current job, returns it and exits. Once the
# orchestrator is gone a result can no longer be recorded, so the grace period
# is short; a worker still running after it (a job in flight, or a worker that
# never reached the router) is cancelled with its step.
signal_step TERM altraj-workers
if ! wait_for "$workers_pid" "$grace"; then
    echo "altraj: workers still running after ${grace}s: cancelling them"
    id=$(step_id altraj-workers)
    if [[ -n $id ]]; then scancel "$id" || true; fi
fi
wait "$workers_pid" 2>/dev/null || true
echo "altraj: done; store $out"
exit "$orch_status"
