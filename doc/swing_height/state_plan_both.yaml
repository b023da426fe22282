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
