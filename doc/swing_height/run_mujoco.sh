#!/bin/sh
# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The swing height on the MuJoCo multibody biped, hard setting (σ 10–30 mm), then the default: the
# periodic choice (corrected_swing) and the look-ahead's (plan_swing both) beside the
# look-ahead with the nominal apex; seeds 2000-2009 × 100 steps, nothing tuned on it.
set -e
cd "$(dirname "$0")/../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
# Measured before the look-ahead's risk gate became the default: the look-ahead as it was.
CLI="$CLI --config doc/state_aware/ungated.yaml"
echo "\$ $CLI evaluate --setting mujoco --sigma-range 0.01,0.03 ..."
$CLI evaluate --setting mujoco --sigma-range 0.01,0.03 --seed 2000:2010 --steps 100 --jobs 2 \
    --policies baseline,corrected_state_plan,corrected_state_plan=doc/swing_height/state_plan_both.yaml,corrected_swing \
    --quiet --json doc/swing_height/report_mujoco_hard.json
# The default setting (σ 2–15 mm): does a raised apex cost anything where σ is small?
$CLI evaluate --setting mujoco --seed 2000:2010 --steps 100 --jobs 2 \
    --policies baseline,corrected_state_plan,corrected_state_plan=doc/swing_height/state_plan_both.yaml,corrected_swing \
    --quiet --json doc/swing_height/report_mujoco_default.json
