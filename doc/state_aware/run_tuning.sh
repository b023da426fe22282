#!/bin/sh
# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The look-ahead's candidate offsets and error nodes, chosen on the tuning seeds and
# reported on disjoint ones, exactly as run for the README (doc/state_aware/README.md).
# Tuning seeds 1000-1029, reporting seeds 2000-2029; three-mass plant, default mismatch.
# Each command writes its JSON summary next to this script; the text goes to stdout.
set -e
cd "$(dirname "$0")/../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
# Measured before the look-ahead's risk gate became the default: the look-ahead as it was.
CLI="$CLI --config doc/state_aware/ungated.yaml"
V=doc/state_aware/variants
OUT=doc/state_aware
VARIANTS="baseline"
for v in c6_n8 c6_n4 c6_n5 c6_n6 c6_n12 c6_n16 c11_n4 c11_n5 c11_n6 c11_n8 wide_n8 small_n5; do
    VARIANTS="$VARIANTS,corrected_state_plan=$V/$v.yaml"
done

step() { echo "\$ $*"; "$@"; }

case "${1:-all}" in
tune|all)
    # 1. every variant on the tuning seeds: hard and default setting, then flat terrain
    step $CLI evaluate --setting hard,default --seed 1000:1030 --steps 300 \
        --policies "$VARIANTS" --quiet --json $OUT/tuning_look_ahead.json
    step $CLI evaluate --setting hard --max-step 0 --seed 1000:1030 --steps 300 \
        --policies "$VARIANTS" --quiet --json $OUT/tuning_look_ahead_flat.json
    ;;
esac
case "${1:-all}" in
report|all)
    # 2. the shipped look-ahead (c11_n5) on the reporting seeds, with the one it replaced
    #    (c6_n8), the periodic answer and the best fixed offsets of the tuning seeds
    POLICIES="baseline,corrected,corrected_state_plan,corrected_state_plan=$V/c6_n8.yaml"
    step $CLI evaluate --setting hard,default --seed 2000:2030 --steps 300 \
        --policies "$POLICIES,fixed=0.013,fixed=0.016,fixed=0.02" --quiet \
        --json $OUT/report_state_plan.json
    step $CLI evaluate --setting hard --max-step 0 --seed 2000:2030 --steps 300 \
        --policies "$POLICIES,fixed=0.016,fixed=0.02" --quiet \
        --json $OUT/report_state_plan_flat.json
    ;;
esac
case "${1:-all}" in
small_sigma|all)
    # 3. below which σ the periodic answer replaces the look-ahead (solver.plan_min_sigma):
    #    chosen on the tuning seeds (the default setting, σ 2-15 mm; hard and flat terrain
    #    have σ >= 10 mm and are not affected up to 10 mm), then the shipped threshold
    #    reported against the look-ahead at every σ
    SMALL="baseline,corrected"
    for v in c11_n5_s0 c11_n5_s4 c11_n5_s6 c11_n5_s8 c11_n5_s10; do
        SMALL="$SMALL,corrected_state_plan=$V/$v.yaml"
    done
    step $CLI evaluate --setting default --seed 1000:1030 --steps 300 --policies "$SMALL" \
        --quiet --json $OUT/tuning_small_sigma.json
    step $CLI evaluate --setting default --seed 2000:2030 --steps 300 \
        --policies "baseline,corrected,corrected_state_plan,corrected_state_plan=$V/c11_n5_s0.yaml" \
        --quiet --json $OUT/report_small_sigma.json
    ;;
esac
case "${1:-all}" in
refine|all)
    # 4. the look-ahead's answer between its grid points (solver.plan_refine): the vertex of
    #    J's parabola around the best candidate, tuning seeds only (not shipped, see README)
    step $CLI evaluate --setting hard,default --seed 1000:1030 --steps 300 \
        --policies "baseline,corrected_state_plan,corrected_state_plan=$V/refine.yaml" \
        --quiet --json $OUT/tuning_refine.json
    ;;
esac
