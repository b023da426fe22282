"""Demo simulation: terrain, perception and a walking robot (the plant)."""
