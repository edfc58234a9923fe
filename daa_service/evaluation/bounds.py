"""What the perfect-knowledge bounds share (``vertical_bound``, ``escape_bound``): the encounter set and its
configuration from the command line, the encounters the unequipped flight has an event in re-flown with a law as
the evaluation flies them (for the law's own result and its take-over time), and the weighted share of them
a bound leaves."""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

from .. import settings
from .closed_loop import LoopSpec
from .encounters import Encounter, load
from .evaluate import run_encounters, unequipped_metrics


def arguments(doc: str, argv: list[str] | None, parents: tuple[argparse.ArgumentParser, ...] = ()):
    """(configuration, every encounter of the directory in sorted order, --json); ``parents``: a bound's own
    options, parsed (and shown by --help) with these."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0], parents=list(parents))
    ap.add_argument("encounters", type=Path)
    ap.add_argument("--config", help="TOML config (default: the embedded default)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    return settings.load(args.config), [load(p) for p in sorted(args.encounters.glob("*.daa"))], args.json


@dataclass(frozen=True, slots=True)
class Reflown:
    enc: Encounter
    takeover_s: float | None  # the law's first take-over
    law_event: bool  # the event again, with the law


def reflown(encs: list[Encounter], event: str, law: str, cfg) -> list[Reflown]:
    """The encounters whose unequipped flight has ``event`` ("nmac", "lowc_suas"), flown with ``law``, each with
    the sensor noise the evaluation gives it (seed 0, its place in the sorted set)."""
    chosen = [(i, e) for i, e in enumerate(encs) if getattr(unequipped_metrics(e), event)]
    logging.getLogger("daa_service").setLevel(logging.ERROR)  # the take-overs are the point, not news (run_job)
    rows, flights = run_encounters([e for _, e in chosen], [i for i, _ in chosen], [law], cfg, LoopSpec(), 0)
    return [Reflown(enc, next((ev.t_s for ev in flight.events if ev.kind == "takeover"), None), bool(row[event]))
            for (_, enc), flight, row in zip(chosen, flights[law], rows)]


def weighted_share(flown: list[Reflown], flags: list[bool]) -> float:
    """The risk ratio of ``flags`` (one per encounter) against the unequipped flights, which all had the event."""
    total = sum(f.enc.weight for f in flown)
    return sum(f.enc.weight for f, x in zip(flown, flags) if x) / total if total else 0.0
