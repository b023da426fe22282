#!/bin/sh
# The default configuration (node.prediction auto, touchdown feedback on) in the
# closed loop, on seeds no configuration was tuned on (7000-7029), beside the baseline,
# the periodic answer and the default with swing heights; and the check that the default
# without feedback reproduces the earlier gated look-ahead runs bit for bit.
# Run from the repository root: sh doc/evaluation/default/run.sh
set -e
out=doc/evaluation/default
ghc=ground-height-corrector
$ghc evaluate --setting hard,default --seed 2000:2030 --steps 300 --jobs 2 --quiet \
    --policies baseline,corrected=$out/no_feedback.yaml --json $out/reproduce_2000.json
$ghc evaluate --setting hard,default,bias+5,bias-5,noise2 --seed 7000:7030 --steps 300 \
    --jobs 2 --quiet --policies baseline,periodic,corrected,corrected_swing \
    --json $out/report_7000.json
$ghc evaluate --setting hard --max-step 0 --seed 7000:7030 --steps 300 --jobs 2 --quiet \
    --policies baseline,periodic,corrected,corrected_swing --json $out/report_7000_flat.json
