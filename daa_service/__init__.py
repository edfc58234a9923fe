"""daa-service: a detect-and-avoid companion service for drones."""

__version__ = "0.1.0"
