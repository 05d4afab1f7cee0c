#!/usr/bin/env bash
# Every policy table of docs/policy.md in one command: the one-block comparison (GF-VLA, ACT, diffusion) and the
# dual-arm multi-step tasks (GF-VLA with object-relative targets, the action head reading the plan as one token per
# node), each task into WORKDIR/<task>:
#
#   recipes/gfvla_policy_tables.sh WORKDIR
#
# Each task runs recipes/gfvla_single_hand_move.sh (record, convert at 5 fps, train each run for TRAIN_MINUTES of
# wall time on one core, evaluate on EVAL_EPISODES held-out seeds from 1000, table and picture). Knobs: TASKS
# ("single_hand_move tower_square letter_L"), TRAIN_MINUTES (17.5 for one block, MULTI_MINUTES = 25 for the others),
# MULTI_EPISODES (300 tower_square trials, 200 letter_L trials as in docs/policy.md), MULTI_CONTINUE_TIMES ("2 3":
# each multi-step run resumed to twice, then three times its steps and evaluated again; "" for none), MULTI_RUNS
# ("gfvla act_guarded diffusion_guarded": LeRobot's ACT and diffusion on the guarded statistics, same budget, not
# resumed), MULTI_ABLATIONS ("use_graph use_cot dual_head": the paper's ablations of GF-VLA, each switch set to false
# in its own run on the same converted data, budget and resumes, into WORKDIR/<task>_no_<switch>; "" for none),
# CPU (0).
set -euo pipefail
WORK=${1:?usage: $0 WORKDIR}
HERE=$(cd "$(dirname "$0")" && pwd)
TASKS=${TASKS:-single_hand_move tower_square letter_L}
mkdir "$WORK"
multi_step() {  # multi_step OUT: the inner recipe on task $T with the multi-step budget and resumes
  TASK=$T TRAIN_MINUTES=${MULTI_MINUTES:-25} CONTINUE_TIMES_gfvla=${MULTI_CONTINUE_TIMES-2 3} \
    bash "$HERE/gfvla_single_hand_move.sh" "$1"
}
SUMMARIES=()
for T in $TASKS; do
  SUMMARIES+=("$T")
  if [ "$T" = single_hand_move ]; then
    TASK=$T TRAIN_MINUTES=${TRAIN_MINUTES:-17.5} bash "$HERE/gfvla_single_hand_move.sh" "$WORK/$T"
  else
    default_episodes=300; [ "$T" = letter_L ] && default_episodes=200
    MULTI_FLAGS="--policy.action_frame=object --policy.action_plan=steps ${GFVLA_FLAGS:-}"
    EPISODES=${MULTI_EPISODES:-$default_episodes} RUNS=${MULTI_RUNS:-gfvla act_guarded diffusion_guarded} \
      GFVLA_FLAGS="$MULTI_FLAGS" multi_step "$WORK/$T"
    for A in ${MULTI_ABLATIONS-use_graph use_cot dual_head}; do
      DATASET="$WORK/$T/data" RUNS=gfvla GFVLA_FLAGS="$MULTI_FLAGS --policy.$A=false" multi_step "$WORK/${T}_no_$A"
      SUMMARIES+=("${T}_no_$A")
    done
  fi
done
for T in "${SUMMARIES[@]}"; do echo "## $T"; cat "$WORK/$T/summary.md"; done | tee "$WORK/tables.md"
