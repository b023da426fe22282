# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Tuning variant: the look-ahead over (offset, swing height) pairs at a swing price of 0.25 per cm.
ground_height_corrector:
  ros__parameters:
    node:
      prediction: state_plan
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "look_ahead"
      swing_cost: 0.25
