#!/bin/sh
# The closed-loop study of the cost, exactly as run for doc/evaluation/study.md.
# Tuning seeds 1000-1029, reporting seeds 2000-2029 (disjoint; the README demo uses 1, 2, 3).
# Each command writes its JSON summary next to this script; the text output goes to stdout.
set -e
cd "$(dirname "$0")/../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
V=doc/evaluation/variants
OUT=doc/evaluation
VARIANTS="baseline"
for v in paper p10 p30 p100 risk10 risk30 risk100 p30_tsat risk10_con2; do
    VARIANTS="$VARIANTS,corrected=$V/$v.yaml"
done

step() { echo "\$ $*"; "$@"; }

case "${1:-all}" in
tune|all)
    # 1. cost variants on the tuning seeds, default and hard setting
    step $CLI evaluate --setting default,hard --seed 1000:1030 --steps 300 \
        --policies "$VARIANTS" --quiet --json $OUT/tuning_cost.json
    # 2. the best fixed offset on the tuning seeds
    step $CLI evaluate --setting default,hard --seed 1000:1030 --steps 300 \
        --search-fixed 0:0.02:11 --quiet --json $OUT/tuning_fixed.json
    ;;
esac
case "${1:-all}" in
report|all)
    # 3. every setting on the reporting seeds: baseline, new default, old (paper) default,
    #    best fixed offset of the tuning seeds (FIXED, mm -> m)
    step $CLI evaluate --setting default,hard,bias+5,bias-5,noise2,mismatch --seed 2000:2030 \
        --steps 300 --policies "baseline,corrected,corrected=$V/paper.yaml,fixed" \
        --fixed-offset "${FIXED:?set FIXED to the best offset of step 2 in m}" --quiet \
        --json $OUT/report.json
    # 4. the MuJoCo plant (about 0.3 s per step): fewer seeds and steps
    step $CLI evaluate --setting mujoco --seed 2000:2010 --steps 150 \
        --policies "baseline,corrected,corrected=$V/paper.yaml,fixed" \
        --fixed-offset "$FIXED" --quiet --json $OUT/report_mujoco.json
    ;;
esac
