# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The shipped look-ahead (eleven candidates × five nodes, periodic below σ = 8 mm) with the
# parabola's vertex between grid points instead of the best grid point.
ground_height_corrector:
  ros__parameters:
    solver:
      plan_refine: true
