#!/usr/bin/env bash
# GF-VLA against LeRobot's ACT and diffusion on one task of the block world, same data, same CPU budget, same seeds:
#
#   recipes/gfvla_single_hand_move.sh WORKDIR            # everything below, into WORKDIR (must not exist)
#
# 1. record EPISODES expert trials (ROS 2 MCAP), convert them at the env's 5 Hz control rate (--fps 5: one dataset
#    frame per env step) with the scene graphs of ENGINE_CONFIG (default recipes/engine_causal_window.yaml, the
#    paper's machine on trailing windows, which the env then runs too; recipes/engine_online.yaml: the online
#    engine), without cameras unless CAMERAS=1;
# 2. `gfvla guard-stats` writes a view of the dataset whose statistics floor the scale of near-constant inputs
#    (roll, pitch: std ~1e-4 rad), for the LeRobot policies' "guarded" runs; GF-VLA applies the same guard itself;
# 3. each run (RUNS: gfvla, and act / diffusion on the raw or guarded statistics) is trained for TRAIN_MINUTES of
#    wall time on the same core: a 300-step calibration run measures this machine's steps per second for that
#    policy, then lerobot-train runs budget x rate steps (STEPS_<run> fixes a count instead);
# 4. `gfvla sim eval-policy` on EVAL_EPISODES held-out seeds from 1000 (the trials used seeds 0..EPISODES-1):
#    TSR with its 95 % Wilson interval, GSR, PSR, 6DPE per run into WORKDIR/eval_<run>.json, the table
#    WORKDIR/summary.md and the picture WORKDIR/success.png (success against training time, per run).
#
# Knobs (environment variables): TASK (single_hand_move), DATASET (a dataset already converted at 5 fps: skips
# recording and converting), EPISODES (100), TRAIN_MINUTES (20 per run),
# EVAL_EPISODES (50), RUNS ("gfvla act_guarded diffusion_guarded act_raw diffusion_raw"), CAMERAS (0; 1 converts
# both 160x120 cameras and the policies read them), BATCH (8), CPU (taskset core, 0), THREADS (torch threads, 1),
# GFVLA_FLAGS (extra --policy.* flags for GF-VLA, e.g. "--policy.use_graph=false" for an ablation), ACT_LR (1e-4;
# LeRobot's default 1e-5 under-fits these budgets), DIFFUSION_LR (1e-4, LeRobot's default), CONTINUE_TIMES_<run>
# (e.g. CONTINUE_TIMES_gfvla="2 3": resume that run to 2x, then 3x its steps and evaluate each; lerobot-train's
# --resume restarts the rate schedule over the new total, so these are not fresh runs of that length),
# TRAIN_SEED (0: lerobot-train's --seed, which draws the initial weights and the batches; another seed is another
# training run of the same data, budget and evaluation seeds).
set -euo pipefail
source "$(dirname "$0")/recipe_setup.sh"
TASK=${TASK:-single_hand_move}
EPISODES=${EPISODES:-100}
TRAIN_MINUTES=${TRAIN_MINUTES:-20}
EVAL_EPISODES=${EVAL_EPISODES:-50}
RUNS=${RUNS:-gfvla act_guarded diffusion_guarded act_raw diffusion_raw}
CAMERAS=${CAMERAS:-0}
BATCH=${BATCH:-8}
CPU=${CPU-0}
THREADS=${THREADS:-1}
ACT_LR=${ACT_LR:-1e-4}
DIFFUSION_LR=${DIFFUSION_LR:-1e-4}
TRAIN_SEED=${TRAIN_SEED:-0}
read -r -a EXTRA <<< "${GFVLA_FLAGS:-}"
MAP="$ROOT/recipes/gfvla_sim_trials_no_cameras.yaml"
if [ "$CAMERAS" = 1 ]; then MAP="$ROOT/recipes/gfvla_sim_trials.yaml"; fi
recipe_start
export OMP_NUM_THREADS=$THREADS
DATA=${DATASET:-$WORK/data}

if [ -z "${DATASET:-}" ]; then
  "${G[@]}" sim record-trials --task "$TASK" --episodes "$EPISODES" --width 160 --height 120 --out "$WORK/trials"
  "${G[@]}" convert trials "$WORK/trials" --map "$MAP" --fps 5 --config "${ENGINE_CONFIG:-$ROOT/recipes/engine_causal_window.yaml}" \
    --out "$DATA" --repo-id "local/$TASK" --no-progress
fi
"${G[@]}" guard-stats "$DATA" --out "$WORK/data_guarded"

# The sizes: GF-VLA h128 x 2 layers (0.5 M parameters, the plan head on one step in four); ACT and diffusion
# scaled to the same CPU (ACT dim 128 with 2 + 2 layers; diffusion's U-Net at 128/256/512 channels), their chunks
# at the env's 5 Hz (ACT 10 predicted / 5 executed like GF-VLA; diffusion horizon 16 / 8 executed). Diffusion
# samples with DDIM in 10 steps: with LeRobot's default 100 DDPM steps one chunk takes seconds on a CPU (an
# evaluation of 50 episodes about an hour); training is the same either way.
flags_for() {
  case $1 in
    gfvla) echo "--policy.type=gfvla --policy.hidden_size=128 --policy.num_hidden_layers=2" \
                "--policy.num_attention_heads=4 --policy.intermediate_size=344 --policy.plan_every=4 ${EXTRA[*]}" ;;
    act_*) echo "--policy.type=act --policy.pretrained_backbone_weights=null --policy.dim_model=128" \
                "--policy.dim_feedforward=512 --policy.n_encoder_layers=2 --policy.n_vae_encoder_layers=2" \
                "--policy.chunk_size=10 --policy.n_action_steps=5 --policy.optimizer_lr=$ACT_LR" ;;
    diffusion_*) echo "--policy.type=diffusion --policy.horizon=16 --policy.n_action_steps=8" \
                      "--policy.pretrained_backbone_weights=null --policy.noise_scheduler_type=DDIM" \
                      "--policy.num_inference_steps=10" \
                      "--policy.down_dims=[128,256,512] --policy.optimizer_lr=$DIFFUSION_LR" ;;
  esac
}
data_for() {
  case $1 in *_guarded) echo "$WORK/data_guarded" ;; *) echo "$DATA" ;; esac
}
train() {  # train RUN OUT STEPS LOG_FREQ
  # shellcheck disable=SC2046
  "${PIN[@]}" "$BIN/lerobot-train" --dataset.repo_id="local/$TASK" --dataset.root="$(data_for "$1")" \
    --dataset.video_backend=pyav $(flags_for "$1") --policy.device=cpu --policy.push_to_hub=false \
    --steps="$3" --batch_size="$BATCH" --num_workers=0 --save_freq="$3" --log_freq="$4" --env_eval_freq=0 \
    --seed="$TRAIN_SEED" --output_dir="$2"
}
evaluate() {  # evaluate RUN NAME: RUN's last checkpoint on the held-out seeds, into eval_NAME.json / .txt
  "${G[@]}" sim eval-policy --policy.path="$WORK/$1/checkpoints/last/pretrained_model" --task "$TASK" \
    --dataset-root "$(data_for "$1")" --episodes "$EVAL_EPISODES" --seed 1000 --out "$WORK/eval_$2.json" \
    | tee "$WORK/eval_$2.txt"
}
TABLE=()
for R in $RUNS; do
  var="STEPS_$R"; N=${!var:-}
  if [ -z "$N" ]; then
    train "$R" "$WORK/calibrate_$R" 300 100 > "$WORK/calibrate_$R.log" 2>&1
    N=$("$PY" "$ROOT/recipes/train_budget.py" steps "$WORK/calibrate_$R.log" "$TRAIN_MINUTES")
  fi
  echo "$R: $N steps"
  echo "$N" > "$WORK/steps_$R"
  START=$SECONDS
  train "$R" "$WORK/$R" "$N" 200 > "$WORK/train_$R.log" 2>&1
  echo "$((SECONDS - START))" > "$WORK/train_$R.seconds"
  evaluate "$R" "$R"
  TABLE+=("$R")
  var="CONTINUE_TIMES_$R"
  for K in ${!var:-}; do  # resume the same run to K times its steps, then evaluate again: success against time
    NK=$((K * N))
    RK="${R}_${NK}_steps"
    echo "$RK: resumed to $NK steps"
    echo "$NK" > "$WORK/steps_$RK"
    START=$SECONDS
    "${PIN[@]}" "$BIN/lerobot-train" --config_path="$WORK/$R/checkpoints/last/pretrained_model/train_config.json" \
      --resume=true --steps="$NK" --save_freq="$NK" --output_dir="$WORK/$R" > "$WORK/train_$RK.log" 2>&1
    PREV=$(cat "$WORK/train_${TABLE[-1]}.seconds")
    echo "$((PREV + SECONDS - START))" > "$WORK/train_$RK.seconds"  # wall time since the run began
    evaluate "$R" "$RK"
    TABLE+=("$RK")
  done
done
"$PY" "$ROOT/recipes/train_budget.py" summary "$WORK" "${TABLE[@]}" | tee "$WORK/summary.md"
"$PY" "$ROOT/recipes/train_budget.py" plot "$WORK" "$WORK/success.png" "${TABLE[@]}"
