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
# A second set of fresh seeds (8000-8029) for the settings the defaults are judged on.
$ghc evaluate --setting hard,default,bias+5 --seed 8000:8030 --steps 300 --jobs 2 --quiet \
    --policies baseline,periodic,corrected,corrected_swing --json $out/report_8000.json
# What the touchdown feedback costs or buys beside the state: the default without it on the
# first fresh set (hard, and flat ground with noise only).
$ghc evaluate --setting hard --seed 7000:7030 --steps 300 --jobs 2 --quiet \
    --policies baseline,corrected=$out/no_feedback.yaml --json $out/no_feedback_7000.json
$ghc evaluate --setting hard --max-step 0 --seed 7000:7030 --steps 300 --jobs 2 --quiet \
    --policies baseline,corrected=$out/no_feedback.yaml --json $out/no_feedback_7000_flat.json
