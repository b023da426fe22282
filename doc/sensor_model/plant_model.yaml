# The corrector's model set to the evaluation plant's own parameters (the default mismatch:
# masses x1.1, contact stiffness x1.5, dt x0.5): a perfectly calibrated corrector, to see how
# much of a gap the plant mismatch explains. `--policies corrected=doc/sensor_model/plant_model.yaml`.
ground_height_corrector:
  ros__parameters:
    robot:
      body_mass: 55.0
      foot_mass: 5.5
      body_pitch_inertia: 5.5
    contact:
      stiffness: 150000.0
    simulation:
      dt: 0.00075
