# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The look-ahead with swing heights (as doc/swing_height/state_plan_both.yaml) at every σ,
# answering only where it predicts that planning at μ can fall; elsewhere the periodic answer.
ground_height_corrector:
  ros__parameters:
    node:
      prediction: state_plan
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "both"
      plan_min_sigma: 0.0
      plan_min_risk: 0.1
