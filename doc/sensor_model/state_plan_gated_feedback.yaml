# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Touchdown feedback with the look-ahead of doc/state_aware/variants/both_risk_s0.yaml
# (offset and swing height from the robot's state, at every σ, only where planning at μ
# can fall; elsewhere the periodic answer):
# `--policies corrected_feedback=doc/sensor_model/state_plan_gated_feedback.yaml`.
ground_height_corrector:
  ros__parameters:
    node:
      prediction: state_plan
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "both"
      plan_min_sigma: 0.0
      plan_min_risk: 0.1
