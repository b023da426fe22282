#!/bin/sh
# The walked-offsets study, exactly as run for doc/walked/README.md.
# Tuning seeds 1000-1029, reporting seeds 2000-2029 (disjoint). Each evaluation writes its
# JSON summary next to this script; the text output goes to stdout.
set -e
cd "$(dirname "$0")/../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
OUT=doc/walked

step() { echo "\$ $*"; "$@"; }

case "${1:-all}" in
build|all)
    # The packaged offsets (config/walked_offsets.json): the packaged model walking a
    # ±30 mm terrain, 14 σ from 2 to 40 mm, 15 offsets each, 6 walks × 300 steps.
    step $CLI walked build --out config/walked_offsets.json --replicas 6
    ;;
esac
case "${1:-all}" in
tune|all)
    step $CLI evaluate --setting hard,default --seed 1000:1030 --steps 300 \
        --policies baseline,corrected_walked --json $OUT/tuning.json
    step $CLI evaluate --setting hard --mismatch none --seed 1000:1030 --steps 300 \
        --policies baseline,corrected,corrected_walked,fixed=0.02 --json $OUT/tuning_calibrated.json
    ;;
esac
case "${1:-all}" in
report|all)
    step $CLI evaluate --setting hard,default --seed 2000:2030 --steps 300 \
        --policies baseline,corrected,corrected_walked,fixed=0.02 --json $OUT/report.json
    step $CLI evaluate --setting hard,default --mismatch none --seed 2000:2030 --steps 300 \
        --policies baseline,corrected,corrected_walked,fixed=0.02 --json $OUT/report_calibrated.json
    step $CLI evaluate --setting hard --max-step 0 --seed 2000:2030 --steps 300 \
        --policies baseline,corrected,corrected_walked,fixed=0.02 --json $OUT/report_flat.json
    step $CLI evaluate --setting mismatch,noise2 --seed 2000:2030 --steps 300 \
        --policies baseline,corrected,corrected_walked --json $OUT/report_other.json
    ;;
esac
case "${1:-all}" in
feedback|all)
    # Touchdown feedback with the walked offsets (corrected_feedback under walked prediction)
    step $CLI --config doc/walked/feedback.yaml evaluate --setting bias+5,bias-5,noise2 \
        --seed 2000:2030 --steps 300 --policies baseline,corrected_walked,corrected_feedback \
        --json $OUT/report_feedback.json
    step $CLI evaluate --setting mujoco --seed 2000:2010 --steps 100 \
        --policies baseline,corrected,corrected_walked --json $OUT/report_mujoco.json
    ;;
esac
