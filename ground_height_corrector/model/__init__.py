"""The reduced three-mass robot model: parameters, pattern, dynamics, indicators."""
