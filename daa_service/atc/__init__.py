"""Seed 002's fleet traffic agent (``daa-service atc``) and each vehicle's side of it (docs/ATC.md)."""
