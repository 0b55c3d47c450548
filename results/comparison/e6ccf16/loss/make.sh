#!/usr/bin/env bash
# Issue 10's per-episode loss analysis: where K-DQN (seed 0, with the safety layer) loses to the
# always-FASTER floor on the same 100 held-out episodes, and pictures of the worst episodes.
# Run from the repository root:  bash results/comparison/loss/make.sh
# SUMO's outputs (about 15 MB a run) go to $WORK (default /tmp/loss) and are not committed.
set -euo pipefail
OUT=results/comparison/loss
WORK=${WORK:-/tmp/loss}
mkdir -p "$WORK"
for mode in normal hard; do
    cell=results/comparison/cells/seed-0__mode-${mode}__algo-kdqn__layer
    # The same episodes as the cell's eval.csv (seed 0, held out) and as results/floors.
    kdqn-sumo run --mode $mode --policy $cell/policy.pt --seed 0 --episodes 100 \
        --csv $WORK/kdqn_$mode.csv --sumo-output $WORK/kdqn_$mode --no-progress
    kdqn-sumo run --mode $mode --policy faster --seed 0 --episodes 100 \
        --csv $WORK/faster_$mode.csv --sumo-output $WORK/faster_$mode --no-progress
    cmp $WORK/kdqn_$mode.csv $cell/eval.csv  # the replay is the cell's evaluation
    cmp $WORK/faster_$mode.csv results/floors/cells/policy-faster__mode-${mode}__seed-0__layer/run.csv
    python scripts/divergence.py $WORK/kdqn_$mode.csv $WORK/faster_$mode.csv \
        --out $OUT/$mode --label-a kdqn --label-b faster
    # the two episodes K-DQN loses most, as each policy drove them
    for ep in $(python -c "import pandas as pd; d = pd.read_csv('$OUT/$mode/episodes.csv'); print(*d.sort_values('time_difference_s').episode.tail(2)[::-1])"); do
        for p in kdqn faster; do
            kdqn-sumo render $WORK/${p}_$mode --episode $ep --out $OUT/$mode/ep${ep}_$p.png
        done
    done
done
