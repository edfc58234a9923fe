"""The generated MAVLink dialect, imported in one place.

ArduPilot's ``ardupilotmega`` dialect (a superset of common) in its MAVLink 2 build; the v2 parser also accepts
MAVLink 1 frames, and a MAVLink 1 peer is answered in MAVLink 1 (see :class:`daa_service.link.codec.MavCodec`).
"""

from pymavlink.dialects.v20 import ardupilotmega as dialect

from ..config import CommanderConfig, ConfigError

__all__ = ["dialect", "COPTER_MODES", "COPTER_MODE_NUMBERS", "check", "mode_name", "mode_number"]

# ArduCopter custom modes (ArduCopter/mode.h), the ones a companion needs to name.
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
    9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
    19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG",
    25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
}
COPTER_MODE_NUMBERS: dict[str, int] = {name: number for number, name in COPTER_MODES.items()}


def mode_name(custom_mode: int) -> str:
    return COPTER_MODES.get(custom_mode, f"MODE_{custom_mode}")


def mode_number(name: str) -> int:
    try:
        return COPTER_MODE_NUMBERS[name]
    except KeyError:
        if name.startswith("MODE_") and name[5:].isdigit():
            return int(name[5:])
        raise ValueError(f"unknown ArduCopter mode {name!r}") from None


def check(commander: CommanderConfig, source: str) -> None:
    """The modes we may take over from are ArduCopter's."""
    unknown = [m for m in commander.takeover_from_modes if m not in COPTER_MODE_NUMBERS]
    if unknown:
        raise ConfigError(f"{source}: key 'commander.takeover_from_modes': got {unknown[0]!r}, expected ArduCopter "
                          f"mode names ({', '.join(sorted(COPTER_MODE_NUMBERS))})")
