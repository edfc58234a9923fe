"""``daa-service atc``: the traffic agent on the fleet's Zenoh bus. It hears every vehicle's status (its
position, for the collision watch), alerts and intent (its own alerts of another of the fleet, named by the
ADS-B address its intent gives), landing status and clearance acknowledgements (checked; the bad ones
counted), steps the agent each second, publishes its clearances on ``daa/<vehicle_id>/clearance`` and its queues
on ``daa/atc/queues`` for the dashboard."""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from dataclasses import asdict

from ..atc.agent import Agent
from ..atc.clearance import MessageError, ack_from_wire, clearance_to_wire, landing_from_wire
from ..clock import Clock
from .bus import Tls, open_session

log = logging.getLogger(__name__)
QUEUES_KEY = "daa/atc/queues"
_RING = 1024


class AgentRunner:
    def __init__(self, agent: Agent, connect: list[str], listen: list[str] = (), mode: str = "peer",
                 clock: Clock | None = None, tls_root_ca_file: str = "") -> None:
        self.agent = agent
        self.connect, self.listen, self.mode = list(connect), list(listen), mode
        self.clock = clock or Clock()
        self._tls = Tls(root_ca_file=tls_root_ca_file)
        self.rejected: dict[str, int] = {}
        self.published = 0
        self.ready = asyncio.Event()

    def _reject(self, why: str) -> None:
        self.rejected[why] = self.rejected.get(why, 0) + 1
        if self.rejected[why] == 1:
            log.warning("traffic agent: rejected a message: %s", why)

    def _drain(self, landing, acks, statuses, alerts=None, intents=None) -> None:
        now = self.clock.now()
        while intents is not None and (s := intents.try_recv()) is not None:
            try:
                d = json.loads(s.payload.to_string())
                vid, icao = d["vehicle_id"], d["icao"]
                assert isinstance(vid, str) and isinstance(icao, int) and 0 < icao < 1 << 24
            except (ValueError, KeyError, TypeError, AssertionError):
                self._reject("intent: no vehicle_id and ICAO address")
                continue
            if str(s.key_expr) == f"daa/{vid}/intent":
                self.agent.identified(vid, icao)
        while alerts is not None and (s := alerts.try_recv()) is not None:
            try:
                d = json.loads(s.payload.to_string())
                vid = d["vehicle_id"]
                items = [(int(a["icao"]), int(a["alert_level"])) for a in d["alerts"] if a.get("icao") is not None]
            except (ValueError, KeyError, TypeError):
                self._reject("alerts: not a daa alerts payload")
                continue
            if str(s.key_expr) == f"daa/{vid}/alerts":
                for icao, level in items:
                    self.agent.alerted(vid, icao, level, now)
        while (s := statuses.try_recv()) is not None:
            try:
                d = json.loads(s.payload.to_string())
                vid, own, armed = d["vehicle_id"], d["ownship"], d.get("armed") is not False
                if own is None:
                    continue  # no position yet
                args = [float(own[k]) for k in ("lat_deg", "lon_deg", "alt_msl_m", "vn_mps", "ve_mps", "vd_mps")]
            except (ValueError, KeyError, TypeError):
                self._reject("status: not a daa status with an ownship")
                continue
            if str(s.key_expr) != f"daa/{vid}/status" or not all(map(math.isfinite, args)):
                self._reject("status: vehicle_id does not match the key, or a position not finite")
                continue
            self.agent.seen(vid, *args, now, armed)
        for st in self._checked(landing, landing_from_wire, "landing"):
            self.agent.heard(st, now)
        for ack in self._checked(acks, ack_from_wire, "clearance_ack"):
            self.agent.acknowledged(ack)

    def _checked(self, channel, from_wire, topic: str):
        """The messages waiting on ``channel`` that parse and were published under their own vehicle's key;
        the others counted by reason."""
        while (s := channel.try_recv()) is not None:
            try:
                msg = from_wire(json.loads(s.payload.to_string()))
            except ValueError as exc:
                self._reject(str(exc) if isinstance(exc, MessageError) else "not JSON")
                continue
            if str(s.key_expr) != f"daa/{msg.vehicle_id}/{topic}":
                self._reject("vehicle_id does not match the key")
                continue
            yield msg

    async def run(self, duration_s: float | None = None) -> None:
        import zenoh

        loop = asyncio.get_running_loop()
        session = await loop.run_in_executor(None, lambda: open_session(
            self.mode, listen=self.listen, connect=self.connect, tls=self._tls))
        # drained channels, not callbacks on Zenoh's threads (see bus.py)
        landing = session.declare_subscriber("daa/*/landing", zenoh.handlers.RingChannel(_RING))
        acks = session.declare_subscriber("daa/*/clearance_ack", zenoh.handlers.RingChannel(_RING))
        statuses = session.declare_subscriber("daa/*/status", zenoh.handlers.RingChannel(_RING))
        alerts = session.declare_subscriber("daa/*/alerts", zenoh.handlers.RingChannel(_RING))
        intents = session.declare_subscriber("daa/*/intent", zenoh.handlers.RingChannel(_RING))
        log.info("traffic agent %s on Zenoh %s %s", self.agent.name, self.mode, self.connect or self.listen)
        self.ready.set()
        t0 = self.clock.now()
        try:
            while duration_s is None or self.clock.now() - t0 < duration_s:
                self._drain(landing, acks, statuses, alerts, intents)
                for c in self.agent.step(self.clock.now(), time.time()):
                    session.put(f"daa/{c.vehicle_id}/clearance", json.dumps(clearance_to_wire(c)))
                    self.published += 1
                st = self.agent.state()
                session.put(QUEUES_KEY, json.dumps({"schema": "daa.atc_queues/1", "agent": self.agent.name,
                                                    "t_s": round(self.clock.now(), 2), **asdict(st)}))
                await self.clock.sleep(1.0)
        finally:
            landing.undeclare()
            acks.undeclare()
            statuses.undeclare()
            alerts.undeclare()
            intents.undeclare()
            await loop.run_in_executor(None, session.close)
