"""Intruder tracking: filterpy Kalman filters (CV, IMM of CV + coordinated turns) and a track manager."""
