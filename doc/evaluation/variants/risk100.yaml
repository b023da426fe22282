# Corrector variant "risk100" for the closed-loop study (merged over the configuration).
ground_height_corrector:
  ros__parameters:
    indicator:
      objective: "fall_probability"
      fall_penalty: 100.0
      names: ["abs_phi_max"]
      weights: [1.0]
      scales: [0.2]
