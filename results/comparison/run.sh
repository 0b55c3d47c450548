#!/usr/bin/env bash
# The paper's comparison (Sec. VI, Table IV): K-DQN against DQN, PPO, A2C and ACKTR, one run per
# algorithm and mode, seed 0, the same number of training episodes, then the greedy policy on
# 100 held-out episodes.
#   bash results/comparison/run.sh [ALGO...]            with the safety layer and the MPC
#   PLAIN=1 bash results/comparison/run.sh [ALGO...]    without them (--no-inspector --no-mpc),
#                                                       as the paper runs its baselines
# Default: all five algorithms; EPISODES (default 2000) sets the training length.
set -euo pipefail
cd "$(dirname "$0")/../.."
EPISODES=${EPISODES:-2000}
ALGOS=${*:-kdqn dqn ppo a2c acktr}
FLAGS=()
SUFFIX=""
if [[ "${PLAIN:-0}" == 1 ]]; then
  FLAGS=(--no-inspector --no-mpc)
  SUFFIX="-plain"
fi
for algo in $ALGOS; do
  for mode in normal hard; do
    out=results/comparison/$algo$SUFFIX/$mode
    kdqn-sumo train --algo "$algo" --mode "$mode" --seed 0 --episodes "$EPISODES" "${FLAGS[@]}" \
      --out "$out"
    kdqn-sumo eval --checkpoint "$out/checkpoint.pt" --mode "$mode" --episodes 100 --seed 0 \
      --csv "$out/eval.csv"
  done
done
