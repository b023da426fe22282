# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The look-ahead from the robot's state choosing the offset and the swing height together:
# every offset of solver.plan_offsets walked at every swing height, from the reported state
# (`--policies corrected_state_plan=doc/swing_height/state_plan_pairs.yaml`).
ground_height_corrector:
  ros__parameters:
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "look_ahead"
