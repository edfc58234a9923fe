"""Conflict detection: pure, vectorised geometry over intruders."""
