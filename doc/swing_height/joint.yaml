# Recorded at revision 84b213f, before the prediction modes and knobs that lost their
# studies were removed; it runs in a checkout of that revision (git worktree add
# ../at-84b213f 84b213f).
ground_height_corrector:
  ros__parameters:
    solver:
      swing_height_mode: joint
