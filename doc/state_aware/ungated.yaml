# The look-ahead as it was before the risk gate became the default: the periodic answer
# below σ = 8 mm, the look-ahead's answer at every state above. The scripts whose figures
# were measured that way pass it with --config, so that they reproduce them.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_min_sigma: 0.008
      plan_min_risk: 0.0
