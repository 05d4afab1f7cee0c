#!/usr/bin/env bash
# GF-VLA trained through SLURM: two jobs, each `accelerate launch` of lerobot-train with PROCESSES CPU processes
# (torch.distributed, gloo), the second resuming the first's checkpoint (--resume=true) once it has ended well.
#
#   DATASET=data/shm recipes/gfvla_train_slurm.sh WORKDIR      # WORKDIR must not exist
#
# Job 1 trains STEPS steps into WORKDIR/run and checkpoints; job 2 (sbatch --dependency=afterok:<job 1>) continues
# from WORKDIR/run/checkpoints/last to RESUME_STEPS. Logs: WORKDIR/train_1.out, WORKDIR/train_2.out. The jobs use
# this checkout's .venv (PY); the cluster is the one sbatch reaches (SLURM_CONF; scripts/slurm_cluster.sh starts
# a one-node one here). With WAIT=1 the recipe stays until both jobs end and exits 1 unless both completed.
#
# Knobs (environment variables): DATASET (required: a converted dataset), REPO_ID (local/<dataset folder name>),
# PARTITION (cpu), PROCESSES (2), CPUS (CPUs per job: PROCESSES), STEPS (1000), RESUME_STEPS (2 x STEPS), BATCH
# (8 per process), MEM (8G per job), TIME (04:00:00), POLICY_FLAGS (extra --policy.* flags, e.g. the sizes),
# TRAIN_FLAGS (extra lerobot-train flags), WAIT (0).
set -euo pipefail
CPU=""  # no taskset: SLURM places the job
source "$(dirname "$0")/recipe_setup.sh"
DATASET=${DATASET:?set DATASET to a converted dataset (gfvla convert ... --out DATASET)}
DATASET=$(cd "$DATASET" && pwd)
REPO_ID=${REPO_ID:-local/$(basename "$DATASET")}
PARTITION=${PARTITION:-cpu}
PROCESSES=${PROCESSES:-2}
CPUS=${CPUS:-$PROCESSES}
STEPS=${STEPS:-1000}
RESUME_STEPS=${RESUME_STEPS:-$((2 * STEPS))}
BATCH=${BATCH:-8}
MEM=${MEM:-8G}
TIME=${TIME:-04:00:00}
WAIT=${WAIT:-0}
read -r -a POLICY <<< "${POLICY_FLAGS:-}"
read -r -a EXTRA <<< "${TRAIN_FLAGS:-}"
command -v sbatch >/dev/null || { echo "gfvla_train_slurm: sbatch not found; run on a SLURM login node, or start the one-node cluster (bash scripts/slurm_cluster.sh start) and export the SLURM_CONF it prints" >&2; exit 1; }
recipe_start
WORK=$(cd "$WORK" && pwd)

# The job: accelerate's --multi_gpu launcher with no GPU visible starts PROCESSES ranks on the CPU (its --cpu flag
# would pick the single-process launcher); the ranks meet on a free port of the job's node.
cat >"$WORK/train.sbatch" <<EOF
#!/usr/bin/env bash
set -euo pipefail
export HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1 CUDA_VISIBLE_DEVICES=""
port=\$("$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
exec "$BIN/accelerate" launch --multi_gpu --num_processes $PROCESSES --num_machines 1 --main_process_port "\$port" \\
  --mixed_precision no --dynamo_backend no "$BIN/lerobot-train" "\$@"
EOF
SBATCH=(sbatch --parsable --partition="$PARTITION" --nodes=1 --ntasks=1 --cpus-per-task="$CPUS"
        --mem="$MEM" --time="$TIME" --kill-on-invalid-dep=yes)

first=$("${SBATCH[@]}" --job-name=gfvla_train_1 --output="$WORK/train_1.out" "$WORK/train.sbatch" \
  --dataset.repo_id="$REPO_ID" --dataset.root="$DATASET" --dataset.video_backend=pyav \
  --policy.type=gfvla --policy.device=cpu --policy.push_to_hub=false "${POLICY[@]}" \
  --steps="$STEPS" --save_freq="$STEPS" --batch_size="$BATCH" --num_workers=0 --env_eval_freq=0 \
  --output_dir="$WORK/run" "${EXTRA[@]}")
second=$("${SBATCH[@]}" --job-name=gfvla_train_2 --output="$WORK/train_2.out" --dependency=afterok:"$first" \
  "$WORK/train.sbatch" --config_path="$WORK/run/checkpoints/last/pretrained_model/train_config.json" \
  --resume=true --output_dir="$WORK/run" --steps="$RESUME_STEPS" --save_freq="$RESUME_STEPS")
echo "gfvla_train_slurm: submitted job $first (steps 0-$STEPS) and job $second (resume to $RESUME_STEPS); logs in $WORK"

if [ "$WAIT" = 1 ]; then
  while [ -n "$(squeue --noheader --jobs="$first,$second" --format=%i 2>/dev/null)" ]; do sleep 2; done
  for j in "$first" "$second"; do
    state=$(scontrol show job "$j" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
    if [ "$state" != COMPLETED ]; then
      echo "gfvla_train_slurm: job $j ended ${state:-unknown}; see $WORK/train_$([ "$j" = "$first" ] && echo 1 || echo 2).out" >&2
      exit 1
    fi
  done
  echo "gfvla_train_slurm: both jobs completed; checkpoint $WORK/run/checkpoints/last"
fi
