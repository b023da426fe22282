# The default configuration without touchdown feedback: the gated look-ahead from the
# plant's state alone (what the earlier reports called corrected_state_plan with the
# shipped gate), to check that the new default reproduces them bit for bit.
ground_height_corrector:
  ros__parameters:
    sensor_model:
      mode: "off"
