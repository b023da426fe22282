# The shipped look-ahead (eleven candidates × five nodes, periodic below σ = 8 mm) with the
# parabola's vertex between grid points instead of the best grid point.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_refine: true
