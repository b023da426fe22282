#!/bin/sh
# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The look-ahead answering only where it sees a risk at μ (solver.plan_min_risk), as run
# for the README: thresholds on the tuning seeds 1000-1029 (hard, default, flat terrain),
# the chosen one (the fewest falls in all three: 0.1, any of the five error nodes falls at
# μ) on both reporting sets, on flat terrain and with the touchdown feedback. The
# ungated look-ahead (doc/swing_height/state_plan_both.yaml) on the reporting seeds is in
# doc/swing_height/report_state_plan_both_*.json and doc/sensor_model/evaluation_both_*.json
# (runs are deterministic per policy and seed: the tuning run below reproduces its figures).
set -e
cd "$(dirname "$0")/../.."
CLI=${CLI:-.venv/bin/ground-height-corrector}
D=doc/state_aware
V=$D/variants
step() { echo "\$ $*"; "$@"; }
# The tuning seeds: hard and default ($2: policies), then flat terrain ($3), into $D/$1*.json.
# Under ungated.yaml, so that the ungated policies (no thresholds of their own) are the
# look-ahead shipped before the gate; every gated variant sets both thresholds itself.
tuning() {
    step $CLI --config $D/ungated.yaml evaluate --setting hard,default --seed 1000:1030 \
        --steps 300 --jobs 2 --quiet --policies "$2" --json $D/$1.json
    step $CLI --config $D/ungated.yaml evaluate --setting hard --max-step 0 --seed 1000:1030 \
        --steps 300 --jobs 2 --quiet --policies "$3" --json $D/$1_flat.json
}
# Both reporting sets, hard and default, then flat terrain pooled: baseline and policy $2.
reporting() {
    for seeds in 2000:2030 3000:3030; do
        step $CLI evaluate --setting hard,default --seed $seeds --steps 300 --jobs 2 --quiet \
            --policies baseline,$2 --json $D/$1_${seeds%%:*}.json
    done
    step $CLI evaluate --setting hard --max-step 0 --seed 2000:2030,3000:3030 --steps 300 \
        --jobs 2 --quiet --policies baseline,$2 --json $D/$1_flat.json
}
UNGATED=corrected_state_plan=doc/swing_height/state_plan_both.yaml
case "${1:-all}" in
tune|all)
    tuning tuning_risk_gate \
        baseline,$UNGATED,corrected_state_plan=$V/both_risk_s0.yaml,corrected_state_plan=$V/both_risk_s8.yaml,corrected_state_plan=$V/both_risk2_s0.yaml \
        baseline,$UNGATED,corrected_state_plan=$V/both_risk_s0.yaml,corrected_state_plan=$V/both_risk2_s0.yaml
    ;;
esac
case "${1:-all}" in
report|all)
    reporting report_risk_gate corrected_state_plan=$V/both_risk_s0.yaml
    for seeds in 2000:2030 3000:3030; do
        step $CLI evaluate --setting bias+5,bias-5,noise2 --seed $seeds --steps 300 --jobs 2 \
            --quiet --policies baseline,corrected_state_plan=$V/both_risk_s0.yaml,corrected_feedback=doc/sensor_model/state_plan_gated_feedback.yaml \
            --json $D/report_risk_gate_feedback_${seeds%%:*}.json
    done
    ;;
esac
case "${1:-all}" in
plain|all)
    # The look-ahead without swing heights, gated the same way, against the one shipped
    # before the gate.
    POLICIES=baseline,corrected_state_plan,corrected_state_plan=$V/c11_n5_risk.yaml
    tuning tuning_risk_gate_plain $POLICIES $POLICIES
    ;;
esac
case "${1:-all}" in
plain_report|all)
    # ... and on the reporting seeds (its ungated runs: report_state_plan*.json).
    reporting report_risk_gate_plain corrected_state_plan=$V/c11_n5_risk.yaml
    ;;
esac
case "${1:-all}" in
mujoco|all)
    # The MuJoCo multibody (nothing tuned on it), as doc/swing_height/run_mujoco.sh.
    step $CLI evaluate --setting mujoco --sigma-range 0.01,0.03 --seed 2000:2010 --steps 100 \
        --jobs 2 --quiet --policies baseline,corrected_state_plan=$V/both_risk_s0.yaml \
        --json $D/report_risk_gate_mujoco_hard.json
    step $CLI evaluate --setting mujoco --seed 2000:2010 --steps 100 --jobs 2 --quiet \
        --policies baseline,corrected_state_plan=$V/both_risk_s0.yaml \
        --json $D/report_risk_gate_mujoco_default.json
    ;;
esac
