ground_height_corrector:
  ros__parameters:
    solver:
      swing_height_mode: joint
