# Look-ahead variant of the small-σ study: the look-ahead at every σ (the setting before the small-σ study), merged over the configuration.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_min_sigma: 0.0
