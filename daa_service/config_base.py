"""What the command line needs of the configuration before it loads one: the error type and the environment
variable naming the file. Kept apart from ``config`` so the file commands (alerting, bands) start without
building the configuration's dataclasses or importing TOML."""

from __future__ import annotations

CONFIG_ENV = "DAA_SERVICE_CONFIG"


class ConfigError(ValueError):
    """A configuration value is missing, unknown or of the wrong type."""
