# Look-ahead variant of the small-σ study: the shipped look-ahead (eleven candidates x five nodes), with the periodic answer below σ = 8 mm, merged over the configuration.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_min_sigma: 0.008
