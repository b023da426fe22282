# Corrector variant "risk10_con2" for the closed-loop study (merged over the configuration).
ground_height_corrector:
  ros__parameters:
    indicator:
      objective: "fall_probability"
      fall_penalty: 10.0
      names: ["abs_phi_max", "abs_phi_con2"]
      weights: [1.0, 0.5]
      scales: [0.2, 0.2]
