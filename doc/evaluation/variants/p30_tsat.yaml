# Corrector variant "p30_tsat" for the closed-loop study (merged over the configuration).
ground_height_corrector:
  ros__parameters:
    indicator:
      objective: "expected_cost"
      fall_penalty: 30.0
      names: ["abs_phi_max", "t_sat"]
      weights: [1.0, 0.5]
      scales: [0.2, 0.5]
