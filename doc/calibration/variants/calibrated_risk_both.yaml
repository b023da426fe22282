# The calibrated model (doc/calibration/mujoco/calibrated.yaml's calibration terms) with
# the shipped look-ahead gate and swing heights, as doc/state_aware/variants/both_risk_s0.yaml:
# the two differ only in the calibration group.
ground_height_corrector:
  ros__parameters:
    calibration: {torque_limit_scale: 0.889008, slip_moment_arm: 0.10683880000000001,
      slip_speed: 0.05, toe_clearance: 0.0028281500000000015, roll_over_impulse: 112.27856}
    node:
      prediction: state_plan
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
      plan_swing: "both"
      plan_min_sigma: 0.0
      plan_min_risk: 0.1
