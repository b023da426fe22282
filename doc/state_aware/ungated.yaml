# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The look-ahead as it was before the risk gate became the default: the periodic answer
# below σ = 8 mm, the look-ahead's answer at every state above. The scripts whose figures
# were measured that way pass it with --config, so that they reproduce them.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_min_sigma: 0.008
      plan_min_risk: 0.0
