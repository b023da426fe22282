ground_height_corrector:
  ros__parameters:
    solver:
      swing_cost: 0.25
