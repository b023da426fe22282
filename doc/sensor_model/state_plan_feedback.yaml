# Touchdown feedback with the look-ahead from the robot's state (node.prediction:
# state_plan): `--policies corrected_feedback=doc/sensor_model/state_plan_feedback.yaml`.
ground_height_corrector:
  ros__parameters:
    node:
      prediction: state_plan
