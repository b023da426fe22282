# The configuration of the marker picture's recording (doc/figures/markers.py): the
# packaged one with the swing-height choice on, so that the markers show the swing apex,
# and every answer drawn (the demo walks many times faster than real time, beyond the
# node.markers_max_rate a robot's perception would come near).
ground_height_corrector:
  ros__parameters:
    solver:
      swing_heights: [0.03, 0.04, 0.05, 0.06]
    node:
      markers_max_rate: 0.0
