# ground_height_corrector parameters, calibrated to: multibody biped (MuJoCo)
# (step lengths 0.25, 0.35, 0.4 m). Written by
# ground-height-corrector calibrate; report.md says how well it fits.
# Use with --params-file (node) or --config (command line).
ground_height_corrector:
  ros__parameters:
    robot: {body_mass: 50.0, foot_mass: 5.0, body_pitch_inertia: 5.0, body_height: 0.9,
      sole_length: 0.272}
    contact: {stiffness: 100000.0, damping: 3000.0}
    stabilizer: {kp: 2000.0, kd: 300.0, limit_mode: weight}
    calibration: {torque_limit_scale: 0.7248828, slip_moment_arm: 0.044227199999999994,
      slip_speed: 0.05, toe_clearance: 0.0026902500000000017, roll_over_impulse: 171.40592}
    walking: {step_length: 0.35, step_duration: 0.8, swing_height: 0.03, double_support_ratio: 0.2}
    simulation: {dt: 0.0015, horizon: 4.8, change_footstep: 3, periodic_tolerance: 1.0e-09,
      periodic_max_iterations: 12}
    falls: {phi_limit: 0.2, max_vertical_offset: 0.5, max_pitch_rate: 20.0}
    indicator:
      names: [abs_phi_max]
      weights: [1.0]
      scales: [0.2]
      fall_penalty: 30.0
      objective: fall_probability
    solver:
      distribution: truncated_gaussian
      n_sigma: 3.0
      grid_points: 161
      min_half_width: 0.005
      max_half_width: 0.15
      min_sigma: 1.0e-05
      num_threads: 0
      table_file: ''
      table_required: true
      walked_file: ''
      table_refine: repeated
      swing_heights: []
      swing_height_mode: plan
      swing_cost: 1.0
      plan_offsets: [0.0, 0.003, 0.006, 0.009, 0.012, 0.015, 0.018, 0.021, 0.024,
        0.027, 0.03]
      plan_nodes: 5
      plan_further_steps: 1
      plan_min_sigma: 0.008
      plan_min_risk: 0.0
      plan_refine: false
      plan_swing: both
    node: {surface_topic: surface_estimate, walking_topic: walking_parameters, output_topic: corrected_surface,
      risk_topic: footstep_risk, input_qos_depth: 10, deadline_fraction: 0.5, max_variance: 0.01,
      unknown_covariance: reject, stamp_reset_after: 5, diagnostics_period: 1.0, warn_rate_limit: 2.0,
      cache_size: 16, warm_up_sigma: 0.01, touchdown_topic: touchdown, autostart: true,
      robot_state_topic: robot_state, prediction: periodic, robot_state_max_age: 0.1}
    sensor_model: {mode: bias_scale, window: 50, min_samples: 20, touchdown_sigma: 0.001,
      outlier_threshold: 3.0, bias_bound: 0.05, scale_min: 0.25, scale_max: 4.0, max_residual: 0.1,
      empirical_min_samples: 100, pairing_max_age: 10.0, state_file: ''}
