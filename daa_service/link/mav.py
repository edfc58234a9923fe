"""The generated MAVLink dialect, imported in one place.

ArduPilot's ``ardupilotmega`` dialect (a superset of common) in its MAVLink 2 build; the v2 parser also accepts
MAVLink 1 frames, and a MAVLink 1 peer is answered in MAVLink 1 (see :class:`daa_service.link.codec.MavCodec`).
"""

from pymavlink.dialects.v20 import ardupilotmega as dialect

from ..config import AUTOPILOT_MODES, CommanderConfig, ConfigError

__all__ = ["dialect", "COPTER_MODES", "COPTER_MODE_NUMBERS", "PX4_MODES", "check", "mode_name", "mode_number",
           "px4_custom_mode", "set_mode_params"]

# ArduCopter custom modes (ArduCopter/mode.h), the ones a companion needs to name.
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
    9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
    19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG",
    25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
}
COPTER_MODE_NUMBERS: dict[str, int] = {name: number for number, name in COPTER_MODES.items()}


# PX4's custom modes (px4_custom_mode.h): main mode in bits 16-23, sub mode (AUTO's) in bits 24-31.
PX4_MODES: dict[tuple[int, int], str] = {
    (1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (4, 1): "AUTO.READY", (4, 2): "AUTO.TAKEOFF",
    (4, 3): "AUTO.LOITER", (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND",
    (4, 8): "AUTO.FOLLOW_TARGET", (4, 9): "AUTO.PRECLAND", (5, 0): "ACRO", (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED", (8, 0): "RATTITUDE", (3, 1): "POSCTL.ORBIT",
}
PX4_MODE_NUMBERS: dict[str, tuple[int, int]] = {name: mm for mm, name in PX4_MODES.items()}


def px4_custom_mode(name: str) -> int:
    main, sub = PX4_MODE_NUMBERS[name]
    return (main << 16) | (sub << 24)


def mode_name(custom_mode: int, autopilot: int = dialect.MAV_AUTOPILOT_ARDUPILOTMEGA) -> str:
    """The mode a HEARTBEAT's ``custom_mode`` names, in its autopilot's vocabulary (PX4's from its
    ``autopilot`` field, ArduCopter's otherwise)."""
    if autopilot == dialect.MAV_AUTOPILOT_PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return PX4_MODES.get((main, sub)) or PX4_MODES.get((main, 0)) or f"MODE_{custom_mode}"
    return COPTER_MODES.get(custom_mode, f"MODE_{custom_mode}")


def set_mode_params(name: str, kind: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1-3 for a mode name: ArduPilot takes its custom mode number in param2, PX4 its
    main mode in param2 and sub mode in param3."""
    base = float(dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if kind == "px4":
        main, sub = PX4_MODE_NUMBERS[name]
        return base, float(main), float(sub)
    return base, float(mode_number(name)), 0.0


def mode_number(name: str) -> int:
    try:
        return COPTER_MODE_NUMBERS[name]
    except KeyError:
        if name.startswith("MODE_") and name[5:].isdigit():
            return int(name[5:])
        raise ValueError(f"unknown ArduCopter mode {name!r}") from None


def check(commander: CommanderConfig, kind: str, source: str) -> None:
    """The modes we may take over from are the autopilot's, and not the one we fly in on PX4 (OFFBOARD belongs
    to whoever streams its setpoints: taking it over would fight that controller)."""
    names, who = (PX4_MODE_NUMBERS, "PX4") if kind == "px4" else (COPTER_MODE_NUMBERS, "ArduCopter")
    unknown = [m for m in commander.takeover_from_modes if m not in names]
    if kind == "px4" and AUTOPILOT_MODES["px4"].control in commander.takeover_from_modes:
        unknown.append(AUTOPILOT_MODES["px4"].control)
    if unknown:
        raise ConfigError(f"{source}: key 'commander.takeover_from_modes': got {unknown[0]!r}, expected {who} "
                          f"mode names ({', '.join(sorted(n for n in names if n != 'OFFBOARD'))})")
