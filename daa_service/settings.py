"""The configuration the service runs: ``config`` loads and checks types and ranges, then each registry checks
the keys that name one of its entries (``resolution``: the law and its options; ``detection``: the alerter;
``link.connstr``: the connection strings; ``link.mav``: the autopilot's mode names; ``status.bus``: the TLS and
access-control files). Everything started from a file or the command line loads through here.
"""

from __future__ import annotations

import os

from . import config
from .config import Config
from .detection import detector
from .link import connstr, mav, signing
from . import resolution
from .resolution import aim
from .status import bus


def check(cfg: Config, source: str) -> Config:
    resolution.check(cfg.resolution, source)
    detector.check(cfg.detection, source)
    try:
        det = detector.make_detector(cfg.detection)
    except config.ConfigError as exc:  # the file the key is in, as every other key's error says
        raise config.ConfigError(f"{source}: {exc}") from None
    aim.check(cfg.resolution, det.volume_horizontal_m, det.volume, source)
    connstr.check(cfg.links, source)
    mav.check(cfg.commander, cfg.links.autopilot_kind, source)
    bus.check(cfg.status, source)
    if cfg.mavlink.signing_key_file:
        signing.load_key(cfg.mavlink.signing_key_file, source)  # present, private and 32 bytes
    return cfg


def load(path: str | os.PathLike | None = None) -> Config:
    """From ``path``, else $DAA_SERVICE_CONFIG, else the embedded default; a bad key stops with a
    ``ConfigError`` naming the file, the key, the value and what was expected."""
    data, source = config.read(path)
    return check(config.from_dict(data, source), source)


def replace(cfg: Config, **sections: dict) -> Config:
    """``config.replace`` with the registries' keys checked too."""
    return check(config.replace(cfg, **sections), "<override>")
