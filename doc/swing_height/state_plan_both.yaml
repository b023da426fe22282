# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The look-ahead over (offset, swing height) pairs, the swing raised further where the
# periodic K(z̃; h), which integrates all of p, asks for more
# (`--policies corrected_state_plan=doc/swing_height/state_plan_both.yaml`).
ground_height_corrector:
  ros__parameters:
    node:
      prediction: state_plan
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "both"
