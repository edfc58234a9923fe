"""Publishing on Zenoh without ever blocking the decision tick.

The service hands payloads to :meth:`StatusBus.offer` (never blocks: a bounded queue drops the oldest and counts
it); a worker thread owns the Zenoh session and does the puts. Zenoh's own callbacks (the config queryable) run
on Zenoh's threads and only read an immutable snapshot. Peers' intents (``daa/*/intent``, cooperative/) are
checked in Zenoh's callback and kept, the newest per peer, for the service to take (:meth:`StatusBus.intents`).
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections import deque
from dataclasses import dataclass

from ..config import ConfigError, StatusConfig
from ..atc.clearance import MessageError, clearance_from_wire
from ..cooperative.intent import Intent, IntentError, from_wire
from . import payloads

log = logging.getLogger(__name__)
_RESTART_SEQ = 50
_INTENT_RING = 256  # peers' intents held between drains; the oldest go first (a newer one supersedes them)
_QUERY_RING = 16
_POLL_S = 0.02  # the longest a peer's intent or a query waits for the bus's thread


@dataclass(frozen=True, slots=True)
class Tls:
    """PEM files for Zenoh's TLS links: the CA to trust, and our certificate and key to listen with."""

    root_ca_file: str = ""
    certificate_file: str = ""
    private_key_file: str = ""

    @classmethod
    def of(cls, cfg: StatusConfig) -> "Tls":
        return cls(cfg.tls_root_ca_file, cfg.tls_certificate_file, cfg.tls_private_key_file)


def check(cfg: StatusConfig, source: str) -> None:
    """The TLS and access-control files named exist and are readable (the private key by us alone)."""
    for key in ("tls_root_ca_file", "tls_certificate_file", "tls_private_key_file", "access_control_file"):
        path = getattr(cfg, key)
        if path and not os.access(path, os.R_OK):
            raise ConfigError(f"{source}: key 'status.{key}': cannot read {path}")
    key = cfg.tls_private_key_file
    if key and os.stat(key).st_mode & 0o077:
        raise ConfigError(f"{source}: key 'status.tls_private_key_file': {key} is readable by others: chmod 600")


def zenoh_config(mode: str, listen: tuple[str, ...] = (), connect: tuple[str, ...] = (),
                 multicast_scouting: bool = False, tls: Tls = Tls(), access_control_file: str = ""):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    if mode == "peer" and not listen:
        listen = ("tcp/127.0.0.1:0",)  # a peer left to Zenoh's default would listen on every interface
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    for key, path in (("root_ca_certificate", tls.root_ca_file), ("listen_certificate", tls.certificate_file),
                      ("listen_private_key", tls.private_key_file)):
        if path:
            c.insert_json5(f"transport/link/tls/{key}", json.dumps(path))
    if access_control_file:
        with open(access_control_file, encoding="utf-8") as f:
            c.insert_json5("access_control", f.read())  # Zenoh checks its own rules' form
    return c


def open_session(mode: str, listen=(), connect=(), multicast_scouting: bool = False, tls: Tls = Tls(),
                 access_control_file: str = ""):
    import zenoh

    return zenoh.open(zenoh_config(mode, tuple(listen), tuple(connect), multicast_scouting, tls, access_control_file))


class StatusBus:
    def __init__(self, cfg: StatusConfig, vehicle_id: str, running_config: dict) -> None:
        self.cfg = cfg
        self.vehicle_id = vehicle_id
        self._config_json = json.dumps(payloads.envelope(vehicle_id, 0.0, 0.0, config=running_config))
        self._queue: deque[tuple[str, str]] = deque(maxlen=cfg.queue_size)
        self._wake = threading.Condition()
        self._stop = False
        self.drops = 0
        self.published = 0
        self.error: str | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._heard: dict[int, Intent] = {}  # peers' newest intents not yet taken, by ICAO
        self._seq: dict[str, int] = {}  # the newest sequence number seen from each vehicle
        self._lock = threading.Lock()
        self.intents_received = 0
        self.intents_rejected: dict[str, int] = {}  # by reason
        self._orders: list = []  # clearances not yet taken
        self.clearances_rejected: dict[str, int] = {}  # malformed ones, by reason

    # -- called from the event loop ---------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="status-bus", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)

    def offer(self, topic: str, payload: dict) -> None:
        """Queue a payload for ``daa/<vehicle>/<topic>``; drops the oldest when full. Never blocks."""
        text = json.dumps(payload, separators=(",", ":"), allow_nan=False)
        with self._wake:
            if len(self._queue) == self._queue.maxlen:
                self.drops += 1
            self._queue.append((topic, text))
            self._wake.notify()

    def offer_intent(self, wire: dict) -> None:
        """Our intent (``cooperative.intent.to_wire``) for ``daa/<vehicle>/intent``."""
        self.offer("intent", wire)

    def intents(self) -> dict[int, Intent]:
        """The peers' intents received since the last call, the newest of each (by ICAO address)."""
        with self._lock:
            out, self._heard = self._heard, {}
        return out

    def _reject(self, reason: str) -> None:
        with self._lock:
            self.intents_rejected[reason] = self.intents_rejected.get(reason, 0) + 1

    def _on_intent(self, sample) -> None:
        """The bus's thread: check a peer's intent and keep it if it is newer than what we had."""
        try:
            intent = from_wire(json.loads(sample.payload.to_string()))
        except (ValueError, UnicodeDecodeError) as exc:  # IntentError and json's errors are ValueErrors
            self._reject(str(exc) if isinstance(exc, IntentError) else "not JSON")
            return
        if intent.vehicle_id == self.vehicle_id:
            return  # our own
        if str(sample.key_expr) != payloads.key(intent.vehicle_id, "intent"):
            self._reject("vehicle_id does not match the key")
            return
        with self._lock:
            last = self._seq.get(intent.vehicle_id, -1)
            if last - _RESTART_SEQ < intent.seq <= last:  # far below: the peer restarted, counting from 1
                self.intents_rejected["older than one already heard"] = \
                    self.intents_rejected.get("older than one already heard", 0) + 1
                return
            self._seq[intent.vehicle_id] = intent.seq
            self._heard[intent.icao] = intent
            self.intents_received += 1

    def _on_clearance(self, sample) -> None:
        """The bus's thread: a clearance from the traffic agent, checked; the tick takes it (``clearances``)."""
        try:
            c = clearance_from_wire(json.loads(sample.payload.to_string()))
        except ValueError as exc:  # MessageError and json's errors are ValueErrors
            with self._lock:
                reason = str(exc) if isinstance(exc, MessageError) else "not JSON"
                self.clearances_rejected[reason] = self.clearances_rejected.get(reason, 0) + 1
            log.warning("clearance rejected: %s", reason)
            return
        with self._lock:
            self._orders.append(c)

    def clearances(self) -> list:
        """The traffic agent's clearances received since the last call, in order."""
        with self._lock:
            out, self._orders = self._orders, []
        return out

    def stop(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(10.0)
            if self._thread.is_alive():
                log.error("status bus: the Zenoh session did not close within 10 s")

    # -- the worker thread ------------------------------------------------------------------------------------
    def _run(self) -> None:
        c = self.cfg
        try:
            session = open_session(c.mode, c.listen, c.connect, c.multicast_scouting, Tls.of(c), c.access_control_file)
        except Exception as exc:  # the bus is optional: the service flies on without it
            self.error = f"cannot open Zenoh session: {exc}"
            log.error("status bus: %s", self.error)
            self._ready.set()
            return
        import zenoh

        vid = self.vehicle_id
        try:
            # Peers' intents and config queries come through bounded channels this thread drains, not Python
            # callbacks: a callback still running on one of Zenoh's threads as the interpreter exits aborts the
            # process (glibc "exception not rethrown": about 1 exit in 50 measured with one subscriber callback).
            pubs = {t: session.declare_publisher(payloads.key(vid, t))
                    for t in (*payloads.TOPICS, "intent", "landing", "clearance_ack")}
            peers = session.declare_subscriber(payloads.key("*", "intent"), zenoh.handlers.RingChannel(_INTENT_RING))
            token = session.liveliness().declare_token(payloads.alive_key(vid))
            queryable = session.declare_queryable(payloads.config_key(vid), zenoh.handlers.RingChannel(_QUERY_RING))
            orders = session.declare_subscriber(payloads.key(vid, "clearance"), zenoh.handlers.RingChannel(_QUERY_RING))
            log.info("status bus: Zenoh %s on %s, publishing daa/%s/*", c.mode, list(c.listen) or list(c.connect), vid)
            self._ready.set()
            while True:
                while (sample := peers.try_recv()) is not None:
                    self._on_intent(sample)
                while (query := queryable.try_recv()) is not None:
                    query.reply(payloads.config_key(vid), self._config_json)
                while (sample := orders.try_recv()) is not None:
                    self._on_clearance(sample)
                with self._wake:
                    if not self._queue and not self._stop:
                        self._wake.wait(_POLL_S)
                    if self._stop and not self._queue:
                        break
                    item = self._queue.popleft() if self._queue else None
                if item is not None:
                    pubs[item[0]].put(item[1])
                    self.published += 1
            queryable.undeclare()
            orders.undeclare()
            peers.undeclare()
            token.undeclare()
            for p in pubs.values():
                p.undeclare()
        finally:
            self._ready.set()
            session.close()

    def summary(self) -> dict:
        with self._lock:
            rejected = dict(self.intents_rejected)
            clearances = dict(self.clearances_rejected)
        return {"published": self.published, "drops": self.drops, "error": self.error,
                "intents_received": self.intents_received, "intents_rejected": rejected,
                "clearances_rejected": clearances}
