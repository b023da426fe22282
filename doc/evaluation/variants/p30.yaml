# Corrector variant "p30" for the closed-loop study (merged over the configuration).
ground_height_corrector:
  ros__parameters:
    indicator:
      objective: "expected_cost"
      fall_penalty: 30.0
      names: ["abs_phi_max"]
      weights: [1.0]
      scales: [0.2]
