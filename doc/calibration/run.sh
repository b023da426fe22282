#!/bin/sh
# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Calibration to the multibody biped and what it gives in closed loop (the README's
# "Calibrating to your robot" figures). About 50 min on 2 cores; run from anywhere.
set -e
cd "$(dirname "$0")/../.."
BASE_CLI=${CLI:-.venv/bin/ground-height-corrector}
# Measured before the look-ahead's risk gate became the default: the look-ahead as it was.
CLI="$BASE_CLI --config doc/state_aware/ungated.yaml"
PY=${PY:-.venv/bin/python}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-61}
# The fit at the step length the corrector walks (s = 0.35 m), then the same values at
# s = 0.25 and 0.40 m without a refit, and one fit over all three step lengths.
$CLI calibrate --reference mujoco --out doc/calibration/mujoco
$PY doc/calibration/other_step_lengths.py > doc/calibration/other_step_lengths.txt
$CLI calibrate --reference mujoco --step-lengths 0.25,0.35,0.40 \
    --out doc/calibration/mujoco_step_lengths
$PY doc/calibration/roll_over_by_step_length.py > doc/calibration/roll_over_by_step_length.txt
# Closed loop on the multibody: the periodic corrector with and without calibration
# (default setting), and baseline / periodic / look-ahead with the calibrated model in
# the hard setting (the uncalibrated look-ahead of the same seeds is in
# doc/swing_height/report_mujoco_hard.json).
CAL=doc/calibration/mujoco/calibrated.yaml
$CLI evaluate --setting mujoco --seed 2000:2010 --steps 100 --jobs 2 \
    --policies baseline,corrected,corrected=$CAL \
    --quiet --json doc/calibration/mujoco/evaluate_mujoco.json
$CLI evaluate --setting mujoco --sigma-range 0.01,0.03 --seed 2000:2010 --steps 100 --jobs 2 \
    --policies baseline,corrected=$CAL,corrected_state_plan=$CAL \
    --quiet --json doc/calibration/mujoco/evaluate_mujoco_hard.json
$PY doc/swing_height/paired.py \
    doc/swing_height/report_mujoco_hard.json,doc/calibration/mujoco/evaluate_mujoco_hard.json \
    'mujoco*' corrected_state_plan corrected_state_plan:calibrated
# The same closed loop with the shipped look-ahead (gated by the state's risk, swing
# heights on), uncalibrated and calibrated in one run, so that the two are paired.
CLI=$BASE_CLI
for SETTING in hard default; do
    # A preset with an override is named with a star (mujoco*).
    if [ "$SETTING" = hard ]; then RANGE="--sigma-range 0.01,0.03"; NAME='mujoco*'
        OUT=evaluate_mujoco_hard_risk_gate
    else RANGE=""; NAME=mujoco; OUT=evaluate_mujoco_risk_gate; fi
    # shellcheck disable=SC2086
    $CLI evaluate --setting mujoco $RANGE --seed 2000:2010 --steps 100 --jobs 2 \
        --policies baseline,corrected_state_plan=doc/state_aware/variants/both_risk_s0.yaml,corrected_state_plan=doc/calibration/variants/calibrated_risk_both.yaml \
        --quiet --json doc/calibration/mujoco/$OUT.json
    $PY doc/swing_height/paired.py doc/calibration/mujoco/$OUT.json "$NAME" \
        corrected_state_plan:both_risk_s0 corrected_state_plan:calibrated_risk_both
done
