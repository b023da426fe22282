# The corrector answering from the packaged walked offsets (for corrected_feedback, which
# then plans the learned (μ + b, c σ) with them, as the node does). Paths from the repository.
ground_height_corrector:
  ros__parameters:
    node:
      prediction: "walked"
    solver:
      walked_file: "config/walked_offsets.json"
