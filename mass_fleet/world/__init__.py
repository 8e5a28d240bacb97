"""The world process: owner of ground truth (source, obstacles, sim clock) and lockstep conductor."""
