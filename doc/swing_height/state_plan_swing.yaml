# The look-ahead from the robot's state (node.prediction: state_plan) with the swing
# heights of corrected_swing: `--policies corrected_state_plan=doc/swing_height/state_plan_swing.yaml`.
ground_height_corrector:
  ros__parameters:
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "periodic"   # h on the periodic K(z̃; h) at the look-ahead's ẑ, as studied
