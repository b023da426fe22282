# ground_height_corrector — the one configuration file.
#
# ROS 2 params-file format, so the same file is passed to the node
# (`--ros-args --params-file config/ground_height_corrector.yaml`) and read by the
# ROS-free numerical core (`ground_height_corrector.model.params.load_config`).
# Every model, walking, indicator, solver and node parameter lives here once.
# To describe another robot, copy this file and edit the `robot`, `contact`,
# `stabilizer` and `walking` groups; nothing in the code is Lola-specific.
#
# Units are SI throughout (m, s, kg, N, rad); each entry names its unit.
# Defaults: a Lola-like robot reduced to the paper's three-mass model and the
# paper's Table I (T = 0.8 s, h = 0.03 m, dt = 1.5 ms, ±80 N·m, 4.8 s runs).
ground_height_corrector:
  ros__parameters:
    robot:
      body_mass: 50.0            # [kg] upper-body point mass m_b (everything above the hips)
      foot_mass: 5.0             # [kg] point mass m_f of each leg, lumped at the foot
      body_pitch_inertia: 5.0    # [kg m^2] upper-body pitch inertia Θ about its own CoM
      body_height: 0.9           # [m] body mass height above the stance-foot plane (LIPM height)
      sole_length: 0.272         # [m] foot length; the stabiliser limit is (sole/2)(m_b+2m_f)g ≈ 80 N·m
    contact:
      stiffness: 100000.0        # [N/m] unilateral vertical spring k_c per foot
      damping: 3000.0            # [N s/m] vertical damper d_c per foot (never pulls)
    stabilizer:
      kp: 2000.0                 # [N m/rad] T_stab = sat(-kp φ - kd φ̇)
      kd: 300.0                  # [N m s/rad]
      # "weight": |T_stab| ≤ (sole/2)(m_b+2m_f)g whenever a foot touches (paper, Table I);
      # "force":  |T_stab| ≤ (sole/2)·ΣF_contact (the CoP must stay under the sole).
      limit_mode: "weight"
    calibration:
      # Corrections of the three-mass model towards the robot it stands for, fitted by
      # `ground-height-corrector calibrate` (derivations in model/dynamics.py). Not robot
      # properties: the multibody validation never uses them. These values switch them off.
      torque_limit_scale: 1.0    # [-] the feet deliver this share of the T_stab limit
      slip_moment_arm: 0.0       # [m] pitch moment per newton of load on a foot sliding forward
      slip_speed: 0.05           # [m/s] sliding speed at which friction is fully developed
      toe_clearance: 0.0         # [m] swing clearance the real toe loses at a plate edge
      roll_over_impulse: 0.0     # [N m s] unmet T_stab impulse that rolls a foot over (0: off)
      load_limit: 0.0            # [-] T_stab cap per newton of foot load, in half soles (0: off)
    walking:
      step_length: 0.35          # [m] s, 0.25…0.45 in the paper
      step_duration: 0.8         # [s] T, one footstep period
      swing_height: 0.03         # [m] h, apex of the swing-foot bump
      double_support_ratio: 0.2  # [-] double-support time / T
    simulation:
      dt: 0.0015                 # [s] fixed RK4 step (Table I)
      horizon: 4.8               # [s] one run (Table I)
      change_footstep: 3         # [-] touchdowns from this one on land on the changed ground
      periodic_tolerance: 1.0e-9 # [-] fixed-point residual accepted for the periodic initial state
      periodic_max_iterations: 12
    falls:
      phi_limit: 0.2             # [rad] |φ| beyond this is a fall (tilt, ≈ 11.5°)
      max_vertical_offset: 0.5   # [m] |z_FoR| beyond this is divergence
      max_pitch_rate: 20.0       # [rad/s] |φ̇| beyond this is divergence
    indicator:
      # K(z̃) = Σ w_i · I_i(z̃) / scale_i over the named indicators; a fall gives fall_penalty.
      # Names: abs_phi_max, phi_range, neg_phi_min, pos_phi_max, abs_phi_con1, abs_phi_con2,
      #        L0_min_drop, t_sat, cop_margin_loss.
      names: ["abs_phi_max"]
      weights: [1.0]
      scales: [0.2]              # same units as each indicator (rad, kg m^2/s, s, m)
      # "expected_cost": the paper's eq. 5, J = E[K], a fall costing fall_penalty inside K
      # (the paper: 1.0). "fall_probability" (shipped): J = fall_penalty · P_fall + E[K | no fall],
      # P_fall = the mass of p beyond the model's fall cliffs. Chosen by the closed-loop study
      # (doc/evaluation/study.md): pricing a fall like a run that reached |φ| = 0.2 rad hardly
      # moves the answer; 30 · P_fall cut falls in the hard setting by 9 % instead of 1 %.
      objective: "fall_probability"
      fall_penalty: 30.0         # [-] weight of P_fall (fall_probability) or K of a fall (expected_cost)
    solver:
      distribution: "truncated_gaussian"  # or "uniform" (bounds μ ± sqrt(3)σ)
      n_sigma: 3.0               # [-] truncated Gaussian support μ ± n σ
      grid_points: 161           # [-] z̃ samples on [-l, l], l = 2 n σ
      min_half_width: 0.005      # [m] smallest l simulated, for tiny σ
      max_half_width: 0.15       # [m] largest l simulated (beyond it every run falls)
      min_sigma: 1.0e-5          # [m] σ below this returns μ without simulating
      num_threads: 0             # [-] numba threads for the batch, 0 = all cores
      table_file: ""             # K table from `ground-height-corrector table build`; "" = none
      table_required: true       # unusable table_file: true = refuse to start, false = warn
      table_refine: repeated     # exact solve for the cache after a table answer: repeated (the gait was answered from the table before), always, never
      # [m] candidate swing-foot apexes of the step onto the estimated foothold; [] = off.
      # Switch on only if the walking controller's swing planner honours the recommended
      # apex published on footstep_risk; recommended: [0.03, 0.04, 0.05, 0.06].
      swing_heights: []
      swing_cost: 1.0            # [-] J per cm of swing height away from walking.swing_height
      # [m] look-ahead candidates δ (from a robot state): plan at μ + δ, each walked
      plan_offsets: [0.0, 0.003, 0.006, 0.009, 0.012, 0.015, 0.018, 0.021, 0.024, 0.027, 0.030]
      plan_nodes: 5              # [-] equal-probability error nodes per look-ahead candidate
      #                            (5 and 3 mm steps: chosen in a closed-loop study, doc/state_aware)
      plan_further_steps: 1      # [steps] the look-ahead simulates after the touchdown (1 and 2
      #                            give the same closed-loop results; 1 is faster)
      plan_min_risk: 0.1         # [-] the look-ahead answers only where it predicts that
      #                            planning at μ falls with at least this probability; below,
      #                            the periodic answer (0 = always the look-ahead's answer;
      #                            0.1 = one of five error nodes falls, chosen in a closed-loop
      #                            study, doc/state_aware)
    node:
      surface_topic: "surface_estimate"
      walking_topic: "walking_parameters"
      output_topic: "corrected_surface"
      risk_topic: "footstep_risk"  # sensor_msgs/JointState per estimate, with swing_heights on
      input_qos_depth: 10        # [-] best-effort keep-last depth of both subscriptions (>= 5)
      deadline_fraction: 0.5     # [-] answer within this fraction of step_duration
      max_variance: 0.01         # [m^2] σ² above this (σ > 0.1 m) is rejected
      unknown_covariance: "reject"  # covariance[0] == -1 (unknown): "reject" or "passthrough"
      stamp_reset_after: 5       # [-] this many estimates stamped backwards in a row: a clock reset (0: never)
      diagnostics_period: 1.0    # [s] /diagnostics publishing period
      warn_rate_limit: 2.0       # [s] same warning at most once per this period
      cache_size: 16             # [-] K curves kept (one per walking/model parameter set)
      warm_up_sigma: 0.01        # [m] σ of the K curve cached at start for `walking` (0: none)
      touchdown_topic: "touchdown"  # geometry_msgs/PointStamped: measured foothold height, stamp of its estimate
      autostart: true            # configure and activate at start (false: wait for a lifecycle manager)
      robot_state_topic: "robot_state"  # std_msgs/Float64MultiArray, labelled: z, z_rate, phi, phi_rate, phase, ...
      # "auto": the look-ahead from a fresh, valid robot_state, the periodic answer without
      # one (a robot that never publishes a state is not warned); "periodic": robot_state
      # unread; "state_plan": the look-ahead, a missing state warned like a stale one.
      prediction: "auto"
      robot_state_max_age: 0.1   # [s] an older robot state gets the periodic answer (counted, warned)
      markers: true              # RViz markers of every answer on ~/markers (visualization_msgs/MarkerArray)
      markers_max_rate: 20.0     # [Hz] at most this many marker arrays per second (0: no bound)
      # Where the robot state comes from: "topic" (robot_state above) or "odometry_imu"
      # (nav_msgs/Odometry + sensor_msgs/Imu + the walking parameters and touchdowns).
      robot_state_source: "topic"
      odometry_topic: "odometry" # nav_msgs/Odometry of the base (robot_state_source: odometry_imu)
      imu_topic: "imu"           # sensor_msgs/Imu on the trunk (robot_state_source: odometry_imu)
      odometry_frame: ""         # required odometry frame ("" = the frame of the estimates)
      base_frame: ""             # required odometry child_frame_id ("" = any)
      imu_frame: ""              # required IMU frame ("" = any)
      gyro_limit: 34.9           # [rad/s] gyro range (2000 deg/s): a reading at it is saturated
      body_offset: 0.0           # [m] the model's body mass above the base frame origin
      reanchor_plan: false       # the controller moves its plan by the error measured at each touchdown
      subtract_compression: true # subtract the model's contact compression from the odometry height
    sensor_model:
      # The sensor's real error, learned from touchdowns: e = z_touch − μ ~ N(b, c²σ² + σ_t²).
      mode: "bias_scale"         # "off", "bias_scale" (plan with μ + b, c σ) or "empirical"
      window: 50                 # [touchdowns] forgetting window W, weight (1 − 1/W)^age
      min_samples: 20            # [touchdowns] in a frame before its b, c are used
      touchdown_sigma: 0.001     # [m] σ_t, noise of the measured touchdown height
      outlier_threshold: 3.0     # [σ] |e − b| / sd where a touchdown counts half (a stone)
      bias_bound: 0.05           # [m] |b| used is at most this
      scale_min: 0.25            # [-] c used is at least this
      scale_max: 4.0             # [-] c used is at most this
      max_residual: 0.1          # [m] |z_touch − μ| beyond this: rejected as absurd
      empirical_min_samples: 100 # [touchdowns] in a frame before the empirical p is used
      pairing_max_age: 10.0      # [s] a touchdown for an estimate received longer ago is late
      state_file: ""             # JSON file the learned model persists in ("" = none)
