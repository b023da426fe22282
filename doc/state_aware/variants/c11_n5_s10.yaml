# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Look-ahead variant of the small-σ study: the shipped look-ahead (eleven candidates x five nodes), with the periodic answer below σ = 10 mm, merged over the configuration.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_min_sigma: 0.010
