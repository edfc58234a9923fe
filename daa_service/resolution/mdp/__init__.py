"""Seed 002's MDP vertical logic: the model (model.py), value iteration offline (solve.py), the table lookup in
the tick (policy.py), and the vertical-only law (law.py). ``default.npz`` is the table that ships."""
