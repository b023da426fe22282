# Planar multibody biped for the independent MuJoCo check of the three-mass model
# (issue 7, the paper's Fig. 9). Read by `ground_height_corrector.validation` only;
# the node never loads it. Plain YAML (not a ROS params file), SI units.
#
# The totals must match the three-mass model of config/ground_height_corrector.yaml:
# trunk.mass = robot.body_mass (everything above the hips), thigh + shank + foot mass =
# robot.foot_mass (one leg), trunk.pitch_inertia = robot.body_pitch_inertia and
# foot.length = robot.sole_length. The loader checks this and refuses a mismatch.
#
# Geometry: the trunk CoM follows the pattern's body trajectory (0.9 m above the
# stance sole), the hips sit com_above_hip below it, and the ankle sits
# ankle_height above the centre of the sole (the three-mass model's contact point).
# With s = 0.35 m the hip-to-ankle distance spans 0.74 ... 0.78 m, i.e. 92 ... 98 %
# of the 0.8 m leg: the constant-height LIPM pattern needs bent knees (≈ 45° at
# mid stance).
#
# The numbers below the masses were found by measurement (see the comments); each
# one that matters for the comparison is varied in the validation report.
multibody:
  trunk:
    mass: 50.0               # [kg] upper body incl. pelvis = robot.body_mass
    pitch_inertia: 5.0       # [kg m^2] about its own CoM = robot.body_pitch_inertia
    com_above_hip: 0.10      # [m] trunk CoM height above the hip axis
    hip_lateral_offset: 0.09 # [m] each hip (and its foot's plate lane) at y = ±this; motion stays planar
  thigh:
    mass: 2.3                # [kg]
    length: 0.40             # [m] hip axis to knee axis
    com_from_joint: 0.17     # [m] CoM below the hip axis
    pitch_inertia: 0.032     # [kg m^2] about its CoM (≈ m L²/12 of a rod)
  shank:
    mass: 1.5                # [kg]
    length: 0.40             # [m] knee axis to ankle axis
    com_from_joint: 0.16     # [m] CoM below the knee axis
    pitch_inertia: 0.020     # [kg m^2] about its CoM
  foot:
    mass: 1.2                # [kg] thigh + shank + foot = 5.0 kg = robot.foot_mass
    # Of it, the sole plate under the sole spring (see contact). It must not be light:
    # MuJoCo integrates the spring's damping implicitly but solves the hard contact below
    # it with the explicit mass matrix, and a light body between the two rings (measured:
    # a 0.2 kg plate under 9000 N s/m keeps a 60 kg robot bouncing at h = 94 µs, 1 kg
    # does not; the rule of thumb is damping · h / mass < 1).
    sole_mass: 1.0           # [kg]
    length: 0.272            # [m] sole length = robot.sole_length
    width: 0.10              # [m] (lateral; only used for the collision box)
    height: 0.04             # [m] box height (sole to top)
    ankle_height: 0.06       # [m] ankle axis above the sole, over the sole centre
    pitch_inertia: 0.002     # [kg m^2] upper foot (ankle bracket) about its CoM
  contact:
    # Each sole is a plate on a vertical spring-damper under the foot, which touches the
    # plates through MuJoCo's near-hard contacts: the spring gives each foot the
    # three-mass model's vertical contact law (k_c, d_c, unilateral through the contact),
    # the hard contact keeps the sole flat under the stabiliser's CoP shift. (MuJoCo's own
    # soft contacts are mass-normalised: under a torque-free ankle the light foot's
    # corners are so soft that the foot rocks and the robot bounces, measured.)
    sole_stiffness: 100000.0 # [N/m] = contact.stiffness of the three-mass model
    sole_damping: 3000.0     # [N s/m] = contact.damping of the three-mass model
    # Coulomb friction, sole against plate. With k_c the stance foot sinks M g / k_c ≈ 6
    # mm, so every swing foot lands ≈ 0.1 T early, still moving forward at ≈ 0.8 m/s with
    # ≈ 4 cm to go. The three-mass point contacts have no friction and let it slide; with
    # μ ≥ 0.5 the foot sticks and the stiff leg servos shove the robot (measured: φ range
    # doubles, ±300 N m hip torques). μ = 0.3 lets the lightly loaded landing foot slide
    # while the stance foot (needing |F_x| / F_z ≈ 0.06) sticks.
    friction: 0.3            # [-]
    # MuJoCo contact of the sole plate: near-hard (impedance ≈ 1), critically damped.
    timeconst: 0.01          # [s] solref
    dampratio: 1.0           # [-] solref
    impedance_min: 0.99      # [-] solimp d0
    impedance_max: 0.999     # [-] solimp dwidth
    impedance_width: 0.001   # [m] solimp width
  servo:
    # Stiff joint position servos (PD with velocity feed-forward) tracking the analytic
    # two-link IK of the ideal trajectories. The leg's vertical stiffness is about
    # knee_kp / 0.15² ≈ 2e6 N/m, 20x the contact spring, so the legs act nearly rigid
    # (measured tracking error < 2.5 mrad).
    hip_kp: 50000.0          # [N m/rad]
    hip_kd: 500.0            # [N m s/rad]
    knee_kp: 50000.0         # [N m/rad]
    knee_kd: 500.0           # [N m s/rad]
    ankle_kp: 2000.0         # [N m/rad] keeps an unloaded foot parallel to the trunk
    ankle_kd: 10.0           # [N m s/rad]
    # Reflected inertia of the joint drives (rotor inertia x gear ratio²), as MuJoCo's
    # joint armature. Zero: the three-mass model has none.
    hip_armature: 0.0        # [kg m^2]
    knee_armature: 0.0       # [kg m^2]
    ankle_armature: 0.0      # [kg m^2]
  stance:
    # A foot's ankle goes from position servo (unloaded) to torque control (its share of
    # T_stab, a CoP shift) as its normal force rises to this.
    load_threshold: 60.0     # [N] ≈ 10 % of the robot's weight
    # The commanded CoP shift of each foot (its T_stab share / its load) is kept within
    # this fraction of the half sole; beyond the sole edge a real foot tips over.
    cop_limit: 0.95          # [-]
    # Foot loads are low-pass filtered (a force sensor's filter) before they are used.
    force_filter: 0.003      # [s]
    # A loaded foot is held flat on the ground (feedback on its pitch to the world). Zero
    # while the foot lies flat; without it a foot pushed over its edge stays tipped (the
    # torque-free ankle has nothing to right it) and the robot ends up on a heel edge.
    flat_kp: 300.0           # [N m/rad]
    flat_kd: 5.0             # [N m s/rad]
  ground:
    plate_thickness: 0.10    # [m] plate boxes (one per foothold, one lane per foot)
    plate_width: 0.14        # [m] lateral width of a plate (lanes are 2 hip_lateral_offset apart)
  simulation:
    # Control (servo references, T_stab, indicator samples) runs at h = dt / control_substeps
    # ≈ 0.75 ms, MuJoCo at h / physics_substeps ≈ 94 µs: damping · h / mass < 1 for the sole
    # plate, the foot and the shank (0.375 ms rings, measured), and φ_max, φ_min are then
    # within 2 % of a run at 47 µs (0.19 ms: within 6 %). Runs near the balance limit stay
    # sensitive to anything, the step size included.
    control_substeps: 2      # [-]
    physics_substeps: 8      # [-]
    # Flat footsteps walked before the scenario's t = 0 (even: foothold parity decides
    # which foot is which). From upright rest, φ's step-to-step range settles to 0.3 mrad
    # in two steps (measured).
    warmup_steps: 2          # [-]
    max_reach: 0.99          # [-] largest hip-to-ankle distance / leg length the IK accepts
