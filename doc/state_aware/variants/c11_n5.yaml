# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Look-ahead variant of the tuning study (candidates every 3 mm from 0 to 30 mm, 5 error nodes), merged over the configuration.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_offsets: [0.0, 0.003, 0.006, 0.009, 0.012, 0.015, 0.018, 0.021, 0.024, 0.027, 0.030]
      plan_nodes: 5
      plan_min_sigma: 0.0      # the look-ahead at every σ, as studied
