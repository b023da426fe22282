# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Touchdown feedback with the look-ahead choosing the offset and the swing height from the
# robot's state (node.prediction: state_plan, solver.swing_heights, plan_swing both):
# `--policies corrected_feedback=doc/sensor_model/state_plan_both_feedback.yaml`.
ground_height_corrector:
  ros__parameters:
    node:
      prediction: state_plan
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "both"
