# The ceiling's candidates: every second offset of solver.plan_offsets (0 … 30 mm in 6 mm
# steps instead of 3 mm), so that its lanes on the multibody fit the study's time.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_offsets: [0.0, 0.006, 0.012, 0.018, 0.024, 0.030]
