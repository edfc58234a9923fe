"""Resolution laws, one module per law, chosen by name from config and the command line."""

from __future__ import annotations

from collections.abc import Callable

from ..config import ConfigError, ResolutionConfig
from .base import Encounter, Law

__all__ = ["DG_COURSES", "LAWS", "OUR_LAWS", "Encounter", "Law", "check", "make_law"]


def _perpendicular(cfg: ResolutionConfig) -> Law:
    from .perpendicular import MovePerpendicular

    return MovePerpendicular(cfg)


def _dg(cfg: ResolutionConfig) -> Law:
    from .dg import DifferentialGeometry

    return DifferentialGeometry(cfg)


def _ndi(cfg: ResolutionConfig) -> Law:
    from .ndi import NdiCone

    return NdiCone(cfg)


def _adrc(cfg: ResolutionConfig) -> Law:
    from .adrc import AdrcCone

    return AdrcCone(cfg)


def _mdp(cfg: ResolutionConfig) -> Law:
    from .mdp.law import MdpLaw

    return MdpLaw(cfg)


def _bluesky_mvp(cfg: ResolutionConfig) -> Law:
    from .bluesky_mvp import BlueSkyMvp

    return BlueSkyMvp(cfg)


LAWS: dict[str, Callable[[ResolutionConfig], Law]] = {
    "perpendicular": _perpendicular,
    "ndi": _ndi,
    "adrc": _adrc,
    "dg": _dg,
    "mdp": _mdp,  # seed 002's vertical logic alone
    "bluesky_mvp": _bluesky_mvp,  # a reference peer, when BlueSky is installed
}
OUR_LAWS = ("perpendicular", "ndi", "adrc", "dg", "mdp")


DG_COURSES = ("arc", "straight")
ARBITERS = ("bands", "candidates")
VERTICALS = ("escape", "mdp", "off")


def check(cfg: ResolutionConfig, source: str) -> None:
    """The resolution section's registry keys: a known law, a known DG course."""
    if cfg.law not in LAWS:
        raise ConfigError(f"{source}: key 'resolution.law': got {cfg.law!r}, expected one of {', '.join(sorted(LAWS))}")
    if cfg.arbiter not in ARBITERS:
        raise ConfigError(f"{source}: key 'resolution.arbiter': got {cfg.arbiter!r}, expected \"bands\" (the "
                          "conflict-free velocity nearest the law's) or \"candidates\" (the law's, or with a "
                          "vertical escape)")
    if cfg.vertical not in VERTICALS:
        raise ConfigError(f"{source}: key 'resolution.vertical': got {cfg.vertical!r}, expected \"escape\" (climb "
                          "away from an intruder below, descend from one above), \"mdp\" (seed 002's MDP) or \"off\"")
    if cfg.mdp_table and (cfg.vertical == "mdp" or cfg.law == "mdp"):
        from .mdp.policy import table_for
        from .mdp.solve import TableError

        try:
            table_for(cfg)
        except TableError as exc:
            raise ConfigError(f"{source}: key 'resolution.mdp_table': {exc}") from None
    from .mdp.policy import FUSIONS

    if cfg.mdp_fusion not in FUSIONS:
        raise ConfigError(f"{source}: key 'resolution.mdp_fusion': got {cfg.mdp_fusion!r}, expected "
                          f"{' or '.join(map(repr, FUSIONS))}")
    if cfg.dg_course not in DG_COURSES:
        raise ConfigError(f"{source}: key 'resolution.dg_course': got {cfg.dg_course!r}, expected \"arc\" "
                          "(constant-curvature evasion) or \"straight\" (the straight CAD course)")


def make_law(cfg: ResolutionConfig) -> Law:
    check(cfg, "<resolution>")
    return LAWS[cfg.law](cfg)
