# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# Look-ahead variant of the tuning study (candidates every 6 mm from 0 to 30 mm, 4 error nodes), merged over the configuration.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_offsets: [0.0, 0.006, 0.012, 0.018, 0.024, 0.030]
      plan_nodes: 4
      plan_min_sigma: 0.0      # the look-ahead at every σ, as studied
