# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
# The shipped look-ahead (eleven offsets × five nodes, no swing heights) at every σ,
# answering only where planning at μ falls on one of its error nodes; elsewhere the
# periodic answer.
ground_height_corrector:
  ros__parameters:
    node:
      prediction: state_plan
    solver:
      plan_min_sigma: 0.0
      plan_min_risk: 0.1
