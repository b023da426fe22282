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
# The best fixed offsets of step 2 (fewest falls on the tuning seeds): default +4 mm, hard +20 mm
# on the plant before its pitch-pivot fix (kept in the report); +16 mm hard after it (step 5).
FIXED="fixed=0.004,fixed=0.02"
case "${1:-all}" in
report|all)
    # 3. every setting on the reporting seeds: baseline, the new default, the old (paper)
    #    default, and both best fixed offsets of the tuning seeds
    step $CLI evaluate --setting default,hard,bias+5,bias-5,noise2,mismatch --seed 2000:2030 \
        --steps 300 --policies "baseline,corrected,corrected=$V/paper.yaml,$FIXED" --quiet \
        --json $OUT/report.json
    # 5. the best fixed offset of the tuning seeds on the fixed plant (hard: +16 mm)
    step $CLI evaluate --setting hard,default,noise2,mismatch,bias+5,bias-5 --seed 2000:2030 \
        --steps 300 --policies baseline,fixed=0.016 --quiet --json $OUT/report_fixed16.json
    # 4. the MuJoCo plant (about 0.3 s per step): 10 seeds x 100 steps, no fixed offset
    step $CLI evaluate --setting mujoco --seed 2000:2010 --steps 100 \
        --policies "baseline,corrected,corrected=$V/paper.yaml" --quiet \
        --json $OUT/report_mujoco.json
    ;;
esac
