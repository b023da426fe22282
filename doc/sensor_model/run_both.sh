#!/bin/sh
# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Touchdown feedback with the look-ahead choosing offset and swing height from the robot's
# state (plan_swing both, chosen for the hard setting in doc/swing_height/run_both.sh),
# against the same configuration without feedback; both reporting sets, run once each.
set -e
cd "$(dirname "$0")/../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
# Measured before the look-ahead's risk gate became the default: the look-ahead as it was.
CLI="$CLI --config doc/state_aware/ungated.yaml"
step() { echo "\$ $*"; "$@"; }
for seeds in 2000:2030 3000:3030; do
    step $CLI evaluate --setting bias+5,bias-5,noise2 --seed $seeds --steps 300 --jobs 2 \
        --policies baseline,corrected_state_plan=doc/swing_height/state_plan_both.yaml,corrected_feedback=doc/sensor_model/state_plan_both_feedback.yaml \
        --quiet --json doc/sensor_model/evaluation_both_${seeds%%:*}.json
done
