#!/bin/sh
# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The look-ahead choosing the offset and the swing height (solver.plan_swing), as run for
# the README: the three modes on the tuning seeds 1000-1029, the chosen one ("both") on
# both reporting sets (2000-2029 and 3000-3029) and on flat terrain.
set -e
cd "$(dirname "$0")/../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
# Measured before the look-ahead's risk gate became the default: the look-ahead as it was.
CLI="$CLI --config doc/state_aware/ungated.yaml"
D=doc/swing_height
step() { echo "\$ $*"; "$@"; }
case "${1:-all}" in
tune|all)
    # The three tuning runs as they were made (each policy's runs depend on its own
    # configuration and seed only, so the split does not change a number).
    step $CLI evaluate --setting hard,default --seed 1000:1030 --steps 300 --jobs 2 \
        --policies baseline,corrected_state_plan,corrected_state_plan=$D/state_plan_swing.yaml,corrected_state_plan=$D/state_plan_pairs.yaml \
        --quiet --json $D/tuning_plan_swing.json
    step $CLI evaluate --setting hard,default --seed 1000:1030 --steps 300 --jobs 2 \
        --policies baseline,corrected_state_plan=$D/state_plan_pairs_cost0.5.yaml,corrected_state_plan=$D/state_plan_pairs_cost0.25.yaml \
        --quiet --json $D/tuning_plan_swing_cost.json
    step $CLI evaluate --setting hard,default --seed 1000:1030 --steps 300 --jobs 2 \
        --policies baseline,corrected_state_plan=$D/state_plan_both.yaml \
        --quiet --json $D/tuning_plan_swing_both.json
    ;;
esac
case "${1:-all}" in
report|all)
    for seeds in 2000:2030 3000:3030; do
        step $CLI evaluate --setting hard,default --seed $seeds --steps 300 --jobs 2 \
            --policies baseline,corrected_state_plan,corrected_state_plan=$D/state_plan_both.yaml \
            --quiet --json $D/report_state_plan_both_${seeds%%:*}.json
    done
    step $CLI evaluate --setting hard --max-step 0 --seed 2000:2030,3000:3030 --steps 300 \
        --jobs 2 --policies baseline,corrected_state_plan,corrected_state_plan=$D/state_plan_both.yaml \
        --quiet --json $D/report_state_plan_both_flat.json
    ;;
esac
