#!/usr/bin/env bash
# The paper's comparison (Sec. VI, Table IV): K-DQN against DQN, PPO, A2C and ACKTR, one run per
# algorithm and mode, seed 0, the same number of training episodes, then the greedy policy on
# 100 held-out episodes. Usage: bash results/comparison/run.sh [ALGO...] (default: all five).
set -euo pipefail
cd "$(dirname "$0")/../.."
EPISODES=${EPISODES:-2000}
ALGOS=${*:-kdqn dqn ppo a2c acktr}
for algo in $ALGOS; do
  for mode in normal hard; do
    out=results/comparison/$algo/$mode
    kdqn-sumo train --algo "$algo" --mode "$mode" --seed 0 --episodes "$EPISODES" --out "$out"
    kdqn-sumo eval --checkpoint "$out/checkpoint.pt" --mode "$mode" --episodes 100 --seed 0 \
      --csv "$out/eval.csv"
  done
done
