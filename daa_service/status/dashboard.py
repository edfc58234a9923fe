"""``daa-service dashboard``: a Zenoh subscriber for any number of vehicles, with a terminal view and a live page.

Zenoh callbacks run on Zenoh's threads; they hand each sample to the event loop with ``call_soon_threadsafe``.
The page (served on 127.0.0.1 by a small asyncio HTTP server) gets the state at ``/state`` and every update as
server-sent events at ``/events``, and redraws without reloading.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import sys
import time
from importlib import resources

from .bus import Tls, open_session

log = logging.getLogger(__name__)
_RING = 4096  # samples held between drains (a fleet of tens of vehicles at their status rates)
_DRAIN_S = 0.1


class DashboardState:
    """Latest payload per vehicle and topic, and who is alive. Event-loop side only.

    ``allow``: the vehicle ids this dashboard was told about; any other (a misconfigured or spoofing peer) is
    still shown, marked ``known: false`` ("unknown vehicle"). Empty: every vehicle is taken as known."""

    def __init__(self, allow: tuple[str, ...] = ()) -> None:
        self.allow = frozenset(allow)
        self.vehicles: dict[str, dict] = {}
        self.listeners: set[asyncio.Queue] = set()
        self.samples = 0

    def apply(self, key: str, payload: dict | None, alive: bool | None = None) -> None:
        parts = key.split("/")
        if len(parts) != 3 or parts[0] != "daa":
            return
        vid, topic = parts[1], parts[2]
        v = self.vehicles.setdefault(vid, {"alive": False, "known": not self.allow or vid in self.allow})
        if topic == "alive":
            if alive is None:
                return  # only liveliness (subscriber or query) says who is alive
            v["alive"] = bool(alive)
        elif payload is not None:
            v[topic] = payload
            self.samples += 1
        event = {"vehicle": vid, "topic": topic, "payload": payload if topic != "alive" else {"alive": v["alive"]},
                 "t": time.time()}
        for q in list(self.listeners):
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()  # a slow page loses old updates, never blocks the others
            q.put_nowait(event)

    def terminal_view(self) -> str:
        lines = [f"daa-service dashboard — {len(self.vehicles)} vehicle(s), {self.samples} samples"]
        for vid, v in sorted(self.vehicles.items()):
            st = v.get("status", {})
            adv = (v.get("advisory") or {}).get("advisory")
            tracks = (v.get("tracks") or {}).get("tracks", [])
            alerts = (v.get("alerts") or {}).get("alerts", [])
            # alerting or being avoided: a straight-line detector clears the threat as the escape starts
            flagged = {a["key"] for a in alerts} | {t["key"] for t in tracks if t.get("avoided")}
            lines.append(f"{vid:12s} {'ALIVE' if v.get('alive') else 'gone '}"
                         f"{'' if v.get('known', True) else ' UNKNOWN VEHICLE'}  mode {st.get('mode')!s:8s} "
                         f"commander {st.get('commander')!s:12s} tracks {len(tracks):3d} alerts {len(flagged):2d}"
                         + (f"  advisory {adv['law']} vs {adv['threat']}" if adv else "")
                         + (f" ({adv['trigger']})" if adv and adv.get("trigger") else ""))
            own = st.get("ownship") or {}
            if own:
                lines.append(f"    at {own.get('lat_deg')}°, {own.get('lon_deg')}°, "
                             f"{own.get('alt_rel_m')} m above home")
            for a in alerts[:3]:
                lines.append(f"    ! {a['key']}: {a['reason']}")
            for e in (st.get("control") or [])[-3:]:
                lines.append(f"    {e['t_s']} s {e['kind']}: {e['reason']}")
            lines += [f"    {x}" for x in negotiation_lines(v.get("intent"))]
            lines += [f"    {x}" for x in atc_lines(v)]
        return "\n".join(lines)


def atc_lines(v: dict) -> list[str]:
    """The traffic agent's queues (its ``daa/atc/queues``), or a vehicle's landing stage and latest clearance
    and answer (docs/ATC.md)."""
    out = []
    q = v.get("queues")
    if isinstance(q, dict):
        holding = ", ".join(f"{k} at fix {s}" for k, s in (q.get("holding") or {}).items()) or "nobody"
        line = f"traffic agent {q.get('agent')}: landing {q.get('landing') or 'nobody'} · holding {holding}"
        if q.get("dropped"):
            line += f" · dropped {', '.join(q['dropped'])}"
        out.append(line)
        out += [f"  {kind} {prio}: {' / '.join(ids)}" for kind, prio, ids in q.get("queue") or []]
    if isinstance(v.get("landing"), dict):
        out.append(f"landing: priority {v['landing'].get('priority')}, stage {v['landing'].get('stage')}")
    c = v.get("clearance")
    if isinstance(c, dict):
        out.append(f"clearance #{c.get('seq')}: {c.get('kind')}{' ' + c['avoid'] if c.get('avoid') else ''}"
                   f" — {c.get('reason')}")
    a = v.get("clearance_ack")
    if isinstance(a, dict):
        answer = "accepted" if a.get("accepted") else f"refused: {a.get('reason')}"
        out.append(f"answered #{a.get('seq')}: {answer}")
    return out


def _role(r: dict) -> str:
    kind = r.get("kind")
    if kind == "offset":
        off = r.get("offset_m") or 0.0
        return f"{r.get('icao', 0):06X} offset {'right' if off >= 0 else 'left'} {abs(off):.0f} m"
    if kind == "speed":
        return f"{r.get('icao', 0):06X} {r.get('speed_mps', 0):.1f} m/s"
    return f"{r.get('icao', 0):06X} {kind}"


def negotiation_lines(intent: dict | None) -> list[str]:
    """A vehicle's cooperative negotiations from its intent (docs/COOPERATIVE.md): with whom, the phase, the
    sector, who computes and each one's role; and what it flies."""
    if not isinstance(intent, dict):
        return []
    out = []
    for o in intent.get("offers") or []:
        line = f"cooperative with {o.get('to', 0):06X}: {o.get('phase')}"
        plan = o.get("plan")
        if plan:
            line += f" · sector {plan.get('sector')}, {plan.get('computing', 0):06X} computes: " + \
                ", ".join(_role(r) for r in plan.get("roles") or [])
        if o.get("reason"):
            line += f" ({o['reason']})"
        out.append(line)
    if intent.get("manoeuvre"):
        out.append(f"flying: {intent['manoeuvre']}")
    return out


def _page(state: DashboardState) -> bytes:
    html = resources.files("daa_service.status").joinpath("dashboard.html").read_text(encoding="utf-8")
    initial = json.dumps(state.vehicles).replace("</", "<\\/")  # stays inside its <script> element
    return html.replace("/*INITIAL_STATE*/", initial).encode()


async def _http(state: DashboardState, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        request = await asyncio.wait_for(reader.readline(), 10)
        while (await reader.readline()) not in (b"\r\n", b"\n", b""):
            pass  # headers: nothing we need
        parts = request.decode(errors="replace").split()
        path = parts[1] if len(parts) > 1 else "/"
        if path == "/":
            body = _page(state)
            writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: text/html; charset=utf-8\r\nCache-Control: no-store\r\n"
                         + f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode() + body)
        elif path == "/state":
            body = json.dumps(state.vehicles).encode()
            writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nCache-Control: no-store\r\n"
                         + f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode() + body)
        elif path == "/events":
            writer.write(b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n"
                         b"Connection: keep-alive\r\n\r\n")
            q: asyncio.Queue = asyncio.Queue(maxsize=256)
            state.listeners.add(q)
            try:
                while True:
                    event = await q.get()
                    writer.write(f"data: {json.dumps(event)}\n\n".encode())
                    await writer.drain()
            finally:
                state.listeners.discard(q)
        else:
            writer.write(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
        await writer.drain()
    except (ConnectionError, asyncio.TimeoutError):
        pass
    finally:
        writer.close()


class Dashboard:
    def __init__(self, connect: list[str], mode: str = "peer", http_host: str = "127.0.0.1", http_port: int = 8765,
                 terminal: bool = True, tls_root_ca_file: str = "", access_control_file: str = "",
                 allow: tuple[str, ...] = ()) -> None:
        self.connect, self.mode = connect, mode
        self._tls = Tls(root_ca_file=tls_root_ca_file)
        self._acl = access_control_file
        self.http_host, self.http_port = http_host, http_port
        self.terminal = terminal
        self.state = DashboardState(allow)
        self.bound_port: int | None = None
        self.ready = asyncio.Event()

    async def run(self, duration_s: float | None = None) -> None:
        loop = asyncio.get_running_loop()
        session = await loop.run_in_executor(None, lambda: open_session(
            self.mode, connect=self.connect, tls=self._tls, access_control_file=self._acl))

        import zenoh

        # Bounded channels drained here, not callbacks on Zenoh's threads (one still running as the interpreter
        # exits aborts the process); a full ring drops the oldest sample: the newest of each topic is what shows.
        sub = session.declare_subscriber("daa/**", zenoh.handlers.RingChannel(_RING))
        live = session.liveliness().declare_subscriber("daa/*/alive", zenoh.handlers.RingChannel(_RING), history=True)
        connections: set[asyncio.Task] = set()

        async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            task = asyncio.current_task()
            connections.add(task)
            try:
                await _http(self.state, reader, writer)
            finally:
                connections.discard(task)

        server = await asyncio.start_server(serve, self.http_host, self.http_port)
        self.bound_port = server.sockets[0].getsockname()[1]
        log.info("dashboard on http://%s:%d/ (Zenoh %s %s)", self.http_host, self.bound_port, self.mode, self.connect)
        self.ready.set()
        try:
            async with server:
                try:
                    await self._serve(loop, session, sub, live, duration_s)
                finally:
                    # An open /events stream waits on its queue for ever: ended here, its socket closed, not
                    # left pending on a loop its owner may close without cancelling it.
                    for task in list(connections):
                        task.cancel()
                    await asyncio.gather(*connections, return_exceptions=True)
        finally:
            live.undeclare()
            sub.undeclare()
            await loop.run_in_executor(None, session.close)

    async def _serve(self, loop, session, sub, live, duration_s: float | None) -> None:
        """Drain the bus into the state, reconcile liveliness and redraw the terminal, for ``duration_s``."""
        t0 = loop.time()
        next_view = t0 + 1.0
        while duration_s is None or loop.time() - t0 < duration_s:
            await asyncio.sleep(_DRAIN_S)
            self._drain(sub, live)
            if loop.time() < next_view:
                continue
            next_view += 1.0
            # Reconcile with a liveliness query too: tokens declared before our link came up are not
            # always replayed to the subscriber.
            alive = await loop.run_in_executor(None, lambda: {
                str(r.ok.key_expr) for r in session.liveliness().get("daa/*/alive", timeout=1.0) if r.ok})
            for vid, v in list(self.state.vehicles.items()):
                key = f"daa/{vid}/alive"
                if v.get("alive") != (key in alive):
                    self.state.apply(key, None, key in alive)
            for key in alive:
                if key.split("/")[1] not in self.state.vehicles:
                    self.state.apply(key, None, True)
            if self.terminal:
                clear = "\x1b[2J\x1b[H" if sys.stdout.isatty() else ""
                print(clear + self.state.terminal_view() + f"\n(page: http://{self.http_host}:"
                      f"{self.bound_port}/)", flush=True)

    def _drain(self, sub, live) -> None:
        while (sample := sub.try_recv()) is not None:
            try:
                payload = json.loads(sample.payload.to_string())
            except ValueError:
                continue
            self.state.apply(str(sample.key_expr), payload)
        while (sample := live.try_recv()) is not None:
            self.state.apply(str(sample.key_expr), None, str(sample.kind).endswith("PUT"))


async def run_router(listen: list[str], duration_s: float | None = None) -> None:
    """A Zenoh router so a fleet can mesh across machines (vehicles and dashboards connect to it)."""
    loop = asyncio.get_running_loop()
    session = await loop.run_in_executor(None, lambda: open_session("router", listen=listen))
    log.info("zenoh router listening on %s", listen)
    try:
        if duration_s is None:
            await asyncio.Event().wait()
        else:
            await asyncio.sleep(duration_s)
    finally:
        await loop.run_in_executor(None, session.close)
