"""Agreeing one sector manoeuvre with a peer: propose → accept or counter → commit, with timeouts. Pure.

Each aircraft broadcasts its side of the negotiation in every intent it publishes (an ``Offer`` to the peer),
so a lost message is simply sent again; answers are matched by the proposer's address and number. One
``Negotiator`` per peer, stepped once a tick with the peer's latest offer to us:

- IDLE, engaged with the peer: PROPOSE our plan (``sectors.plan``: the seed's sector roles, the computing aircraft
  named in it). A peer's proposal is answered from any state but COMMITTED: ACCEPT when our own view agrees (our
  role within our limits, the pair clear), else COUNTER with the plan as we see it, else abort.
- PROPOSED: an accept COMMITS the plan; a counter commits the counter when our view agrees, else aborts. Both
  proposing (both saw the conflict): the lower address's proposal stands, the other answers it.
- ANSWERED: the proposer's commit COMMITS (the plan must be one we agreed to). IDLE again while the peer still
  commits to a plan with us (we let it go first): rejoin it. COMMITTED and the peer proposes anew: answer it.
- Any wait longer than ``answer_timeout_s``, a silent peer (its intent older than the intent timeout), a peer's
  abort, a plan we cannot fly, or the caller's override: FALLBACK — non-cooperative avoidance for the rest of the
  encounter, saying so (abort) to the peer. Not engaged for twice the answer timeout: IDLE.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable

from .sectors import Plan

IDLE, PROPOSED, ANSWERED, COMMITTED, FALLBACK = "idle", "proposed", "answered", "committed", "fallback"
STATES = (IDLE, PROPOSED, ANSWERED, COMMITTED, FALLBACK)
PROPOSE, ACCEPT, COUNTER, COMMIT, ABORT = "propose", "accept", "counter", "commit", "abort"
PHASES = (PROPOSE, ACCEPT, COUNTER, COMMIT, ABORT)


@dataclass(frozen=True, slots=True)
class Offer:
    """Our side of the negotiation with ``to``: the proposal numbered ``number`` by ``proposer``."""

    to: int  # the peer's ICAO address
    proposer: int
    number: int
    phase: str
    plan: Plan | None = None
    reason: str = ""


class Negotiator:
    """The negotiation with one peer (see the module's docstring)."""

    def __init__(self, own_icao: int, peer_icao: int, answer_timeout_s: float) -> None:
        self.own, self.peer = own_icao, peer_icao
        self.timeout_s = answer_timeout_s
        self.state = IDLE
        self.plan: Plan | None = None  # the committed plan
        self.offer: Offer | None = None  # what we broadcast
        self.reason = ""
        self._since = 0.0  # when the current wait started
        self._number = 0  # our proposals' numbers
        self._answered: tuple[int, int] | None = None  # (proposer, number) we answered
        self._engaged_t = -float("inf")  # when last engaged with the peer
        self._agreed: tuple[int, int] | None = None  # (proposer, number) of the committed plan
        self.committed_s = -float("inf")  # when
        self._now = -float("inf")

    def step(self, now: float, peer_offer: Offer | None, peer_fresh: bool, engaged: bool,
             make_plan: Callable[[], Plan | str], acceptable: Callable[[Plan], str | None]) -> str:
        """Advance on the peer's latest offer to us; ``make_plan`` our view's plan (or why there is none),
        ``acceptable`` None when we can fly a plan, else why not. Returns the state."""
        self._now = now
        o = peer_offer if peer_offer is not None and peer_offer.to == self.own else None
        if engaged:
            self._engaged_t = now
        elif now - self._engaged_t > 2.0 * self.timeout_s and (o is None or self.state in (COMMITTED, FALLBACK)):
            self._reset()  # disengaged for a while (an alert level that flickers does not restart it)
            return self.state
        if self.state == IDLE and not engaged and (o is None or o.phase != PROPOSE):
            return self.state
        if not peer_fresh:
            if self.state not in (IDLE, FALLBACK):
                self._fallback("the peer's intent went silent")
            return self.state
        if self.state == FALLBACK:
            return self.state
        if o is not None and o.phase == ABORT and self.state != IDLE:  # an aborting peer answers nothing
            self._fallback(f"the peer aborted ({o.reason})" if o.reason else "the peer aborted", "the peer aborted")
            return self.state
        if o is not None and o.phase == PROPOSE and (o.proposer, o.number) != self._answered \
                and (self.state != COMMITTED or (o.proposer, o.number) != self._agreed):
            # a new proposal (a committed peer that proposes again has dropped the old plan)
            if self.state != PROPOSED or o.proposer < self.own:  # both proposing: the lower address stands
                self._answer(now, o, make_plan, acceptable)
                return self.state
        if self.state == IDLE and o is not None and o.phase == COMMIT and o.plan is not None:
            why = acceptable(o.plan)  # engaged again, the peer still on a plan with us we had let go: rejoin it
            if why is None:
                self._answered = (o.proposer, o.number)
                self._commit(o.plan)
                return self.state
        if self.state == IDLE:
            p = make_plan()
            if isinstance(p, str):
                self._fallback(p)
            else:
                self._number += 1
                self.offer = Offer(self.peer, self.own, self._number, PROPOSE, p)
                self.state, self._since = PROPOSED, now
        elif self.state == PROPOSED:
            mine = o is not None and o.proposer == self.own and o.number == self._number
            if mine and o.phase == ACCEPT:
                self._commit(self.offer.plan)
            elif mine and o.phase == COUNTER and o.plan is not None:
                self._commit_if(o.plan, acceptable, "the peer's counter")
            elif now - self._since > self.timeout_s:
                self._fallback(f"no answer to the proposal within {self.timeout_s:g} s")
        elif self.state == ANSWERED:
            if o is not None and o.phase == COMMIT and (o.proposer, o.number) == self._answered:
                self._commit_if(o.plan, acceptable, "the peer committed a plan we cannot fly")
            elif now - self._since > self.timeout_s:
                self._fallback(f"no commit within {self.timeout_s:g} s of our answer")
        return self.state

    def override(self, reason: str) -> None:
        """Our own detect-and-avoid takes over from a committed or pending plan."""
        if self.state not in (IDLE, FALLBACK):
            self._fallback(reason)

    def _answer(self, now: float, o: Offer, make_plan, acceptable) -> None:
        self._answered = (o.proposer, o.number)
        self._since = now
        why = acceptable(o.plan) if o.plan is not None else "no plan"
        if why is None:
            self.state, self.offer = ANSWERED, Offer(self.peer, o.proposer, o.number, ACCEPT, o.plan)
            return
        mine = make_plan()
        if isinstance(mine, Plan) and acceptable(mine) is None and not mine.same_manoeuvres(o.plan or mine):
            self.state, self.offer = ANSWERED, Offer(self.peer, o.proposer, o.number, COUNTER, mine, why)
            return
        self._fallback(why if isinstance(mine, Plan) else f"{why}; {mine}")

    def _commit_if(self, plan: Plan | None, acceptable, refusal: str) -> None:
        """Commit ``plan`` when we can fly it, else fall back saying why."""
        why = acceptable(plan) if plan is not None else "no plan"
        if why is None:
            self._commit(plan)
        else:
            self._fallback(f"{refusal}: {why}")

    def _commit(self, plan: Plan) -> None:
        self.state, self.plan, self.reason, self.committed_s = COMMITTED, plan, "", self._now
        proposer, number = (self.own, self._number) if self.offer and self.offer.proposer == self.own \
            and self.offer.phase == PROPOSE else self._answered
        self._agreed = (proposer, number)
        self.offer = Offer(self.peer, proposer, number, COMMIT, plan)

    def _fallback(self, reason: str, tell: str | None = None) -> None:
        """Non-cooperative from here; the peer is told ``tell`` (else the reason)."""
        proposer, number = (self.offer.proposer, self.offer.number) if self.offer else (self.own, 0)
        self.state, self.plan, self.reason = FALLBACK, None, reason
        self.offer = Offer(self.peer, proposer, number, ABORT, None, reason if tell is None else tell)

    def _reset(self) -> None:
        self.state, self.plan, self.offer, self.reason, self._answered, self._agreed = IDLE, None, None, "", None, None
