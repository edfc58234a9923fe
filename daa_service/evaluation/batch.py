"""Many pipelines' ticks in lockstep, their work done together: the batched backend of fast time.

``run_ticks`` advances every pipeline's ``tick`` generator to its next piece of work, does all pending work of
one kind in one vectorised call — every tracker's IMM updates (``tracking.manager.step_many``), every track's
prediction (``Prediction``), every track's closest approach for the traffic screen, every pair's detector
geometry and the alert filters of every vehicle (one shared
``AlertFilterBank``) — and resumes the generators with their answers, until every tick has returned. Nothing
here decides anything: the answers are what each piece of work's own ``run`` would give, computed for many.
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np

from ..detection.alerting import AlertFilterBank, FilterScope
from ..detection.detector import filtered, within_screen
from ..pipeline import Detect, Predict, Screen, Tick, TrackStep, Work
from ..tracking.manager import Prediction, TrackManager, step_many


def run_ticks(ticks: list[Generator[Work, object, Tick]]) -> list[Tick]:
    """Run every tick generator to its end, batching their work; the ticks in the same order."""
    out: list[Tick | None] = [None] * len(ticks)
    pending: dict[int, Work] = {}
    for i, gen in enumerate(ticks):
        _advance(i, gen, None, pending, out)
    while pending:
        # The earliest kind of work first: a tick that skips a step (no traffic to screen, say) waits for the
        # others, so each kind is one batch per round of ticks.
        kind = next(k for k in _DO if any(type(w) is k for w in pending.values()))
        idx = [i for i, w in pending.items() if type(w) is kind]
        for i, answer in zip(idx, _DO[kind]([pending.pop(i) for i in idx])):
            _advance(i, ticks[i], answer, pending, out)
    return out  # type: ignore[return-value]


def _advance(i: int, gen, answer, pending: dict, out: list) -> None:
    try:
        pending[i] = gen.send(answer)
    except StopIteration as done:
        out[i] = done.value


def _track(works: list[TrackStep]) -> list[list[str]]:
    batched = [k for k, w in enumerate(works) if isinstance(w.tracker, TrackManager)]
    answers: list = [None] * len(works)
    gone = step_many([works[k].tracker for k in batched], [works[k].t_s for k in batched],
                     [works[k].reports for k in batched], [works[k].ownship for k in batched])
    for k, g in zip(batched, gone):
        answers[k] = g
    return [a if a is not None else w.run() for a, w in zip(answers, works)]


def _predict(works: list[Predict]) -> list:
    answers: list = [None] * len(works)
    by_time: dict[float, list[int]] = {}
    for k, w in enumerate(works):
        if isinstance(w.tracker, TrackManager):
            by_time.setdefault(w.t_s, []).append(k)
        else:
            answers[k] = w.run()
    for t_s, ks in by_time.items():
        pred = Prediction([works[k].tracker for k in ks], t_s, [works[k].ownship for k in ks])
        for j, k in enumerate(ks):
            answers[k] = pred.view(j)
    return answers


def _screen(works: list[Screen]) -> list[bool]:
    """One closest-approach call over every vehicle's tracks."""
    counts = [len(w.snapshot.keys) for w in works]
    if not sum(counts):
        return [False] * len(works)
    snaps = [w.snapshot for w in works]
    own_v = np.array([(s.ownship.vn_mps, s.ownship.ve_mps, s.ownship.vd_mps) for s in snaps])
    rel_p = np.concatenate([s.rel_position_m for s in snaps])
    rel_v = np.concatenate([s.velocity_mps for s in snaps]) - np.repeat(own_v, counts, axis=0)
    near = within_screen(works[0].detector, rel_p, rel_v)  # every detector is alike
    owner = np.repeat(np.arange(len(works)), counts)
    out = np.zeros(len(works), bool)
    out[owner[near]] = True
    return out.tolist()


def _detect(works: list[Detect]) -> list:
    """One geometry call over every pair (at the ownship's velocity, and at the resume velocity where asked),
    one alert-filter update over every vehicle whose filters share a bank, then each vehicle's assessment."""
    with_cov = [w for w in works if w.snapshot.position_cov is not None]
    if len(with_cov) != len(works):  # dead-reckoned snapshots carry no covariances: each on its own
        return [w.run() for w in works]
    resuming = [w for w in works if w.resume_velocity is not None]
    snaps = [w.snapshot for w in works] + [w.snapshot for w in resuming]
    counts = [len(s.keys) for s in snaps]
    if not sum(counts):
        return [w.run() for w in works]
    bounds = np.cumsum([0] + counts).tolist()
    spans = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
    own_v = np.array([(s.ownship.vn_mps, s.ownship.ve_mps, s.ownship.vd_mps) for s in snaps[:len(works)]]
                     + [w.resume_velocity for w in resuming])
    traffic = [s.velocity_mps for s in snaps[:len(works)]] + [
        w.snapshot.velocity_mps if w.traffic_on_resume is None else w.traffic_on_resume for w in resuming]
    rel_p, vel, pos_cov, vel_cov = (np.concatenate(x) for x in zip(*[
        (s.rel_position_m, v, s.position_cov, s.velocity_cov) for s, v in zip(snaps, traffic)]))
    rel_v = vel - np.repeat(own_v, counts, axis=0)
    geometry = works[0].detector.geometry(rel_p, rel_v, pos_cov, vel_cov)  # pure, and every detector is alike
    levels = _filtered(works, geometry.levels, spans, geometry.early)
    out, resume_spans = [], iter(spans[len(works):])
    for w, own, lv in zip(works, spans, levels):
        clear = geometry.clear[next(resume_spans)] if w.resume_velocity is not None else None
        out.append((w.detector.assessment(geometry.rows(own), lv), clear))
    return out


def _filtered(works: list[Detect], raw_levels: np.ndarray, spans: list[slice], early: np.ndarray | None
              ) -> list[np.ndarray]:
    """Each vehicle's filtered levels: one update for vehicles whose filters are scopes of one bank."""
    scopes = [w.detector.filters for w in works]
    banks = {id(f.bank) for f in scopes if isinstance(f, FilterScope)}
    if len(banks) != 1 or not all(isinstance(f, FilterScope) for f in scopes):
        return [filtered(w.detector, w.snapshot.keys, raw_levels[sp], w.snapshot.t_s,
                         None if early is None else early[sp]) for w, sp in zip(works, spans)]
    bank: AlertFilterBank = scopes[0].bank
    keys = [k for f, w in zip(scopes, works) for k in f.keys(w.snapshot.keys)]
    stop = spans[len(works) - 1].stop
    if not keys:
        return [raw_levels[sp] for sp in spans[:len(works)]]
    now = np.repeat([w.snapshot.t_s for w in works], [len(w.snapshot.keys) for w in works])
    levels = bank.update_slots(bank.slots(keys), raw_levels[:stop], now, None if early is None else early[:stop])
    return [levels[sp] for sp in spans[:len(works)]]


_DO = {TrackStep: _track, Predict: _predict, Screen: _screen, Detect: _detect}
