"""Simulation: kinematics (Eq. 1, 2, 7) and the world (map, obstacles, collisions)."""
