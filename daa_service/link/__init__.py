"""The MAVLink boundary: the only package that imports pymavlink (and, later, mavsdk)."""
