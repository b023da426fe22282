#!/bin/sh
# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# A second reporting set: seeds 3000-3029, never used before, run once for the shipped
# cost and every prediction it was compared with, and reported whatever it showed.
set -e
cd "$(dirname "$0")/../../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
# Measured before the look-ahead's risk gate became the default: the look-ahead as it was.
CLI="$CLI --config doc/state_aware/ungated.yaml"
OUT=doc/evaluation/seeds3000
step() { echo "\$ $*"; "$@"; }
step $CLI evaluate --setting hard,default --seed 3000:3030 --steps 300 --jobs 2 \
    --policies baseline,corrected,corrected_swing,corrected_state_plan,corrected_state_plan=doc/state_aware/variants/refine.yaml,corrected_state_plan=doc/swing_height/state_plan_swing.yaml,fixed=0.016 \
    --quiet --json $OUT/hard_default.json
step $CLI evaluate --setting hard --max-step 0 --seed 3000:3030 --steps 300 --jobs 2 \
    --policies baseline,corrected,corrected_state_plan,fixed=0.016,fixed=0.02 \
    --quiet --json $OUT/flat.json
