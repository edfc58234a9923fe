"""MAVLink endpoints over real loopback sockets."""

import asyncio
import socket


from daa_service.clock import Clock
from daa_service.link.codec import MavCodec
from daa_service.link.transport import Endpoint


class Inbox:
    def __init__(self):
        self.msgs = []
        self.event = asyncio.Event()

    def __call__(self, endpoint, msg, t):
        self.msgs.append(msg)
        self.event.set()

    async def wait_for(self, n, timeout=5.0):
        async def _w():
            while len(self.msgs) < n:
                self.event.clear()
                await self.event.wait()
        await asyncio.wait_for(_w(), timeout)


def endpoint(name, conn, inbox, sysid=1, comp=191, **kw):
    return Endpoint(name, conn, MavCodec(sysid, comp), inbox, Clock().now, **kw)


def heartbeat(ep):
    return ep.codec.mav.heartbeat_encode(18, 8, 0, 0, 4)


async def test_udpin_and_udpout_talk_both_ways():
    a_in, b_in = Inbox(), Inbox()
    server = endpoint("server", "udpin:127.0.0.1:0", a_in, sysid=1, comp=1)
    ts = asyncio.create_task(server.run())
    await server.ready.wait()
    client = endpoint("client", f"udpout:127.0.0.1:{server.bound_port}", b_in)
    tc = asyncio.create_task(client.run())
    await client.ready.wait()
    assert not server.send(heartbeat(server))  # nobody has spoken to udpin yet: nowhere to answer
    client.send(heartbeat(client))
    await a_in.wait_for(1)
    assert server.connected and a_in.msgs[0].get_srcComponent() == 191
    server.send(heartbeat(server))
    await b_in.wait_for(1)
    assert b_in.msgs[0].get_srcComponent() == 1
    ts.cancel(), tc.cancel()


async def test_tcp_client_reconnects_with_backoff_when_the_server_returns():
    srv_in, cli_in = Inbox(), Inbox()
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    client = endpoint("client", f"tcp:127.0.0.1:{port}", cli_in, reconnect_initial_s=0.05, reconnect_max_s=0.2)
    tc = asyncio.create_task(client.run())
    await asyncio.sleep(0.4)  # nobody listening yet: retries with backoff
    assert not client.connected and client.reconnects >= 2
    server = endpoint("server", f"tcpin:127.0.0.1:{port}", srv_in, sysid=1, comp=1)
    ts = asyncio.create_task(server.run())
    await asyncio.wait_for(client.ready.wait(), 3)
    for _ in range(50):
        if client.connected and server.connected:
            break
        await asyncio.sleep(0.02)
    client.send(heartbeat(client))
    await srv_in.wait_for(1)
    # Server goes away (link loss), then comes back: the client reconnects by itself.
    ts.cancel()
    await asyncio.gather(ts, return_exceptions=True)
    for _ in range(100):
        if not client.connected:
            break
        await asyncio.sleep(0.02)
    assert not client.connected
    srv2_in = Inbox()
    server2 = endpoint("server2", f"tcpin:127.0.0.1:{port}", srv2_in, sysid=1, comp=1)
    ts2 = asyncio.create_task(server2.run())
    for _ in range(200):
        if client.connected:
            break
        await asyncio.sleep(0.02)
    assert client.connected
    client.send(heartbeat(client))
    await srv2_in.wait_for(1)
    ts2.cancel(), tc.cancel()


async def test_malformed_and_truncated_frames_over_a_socket_are_counted_and_skipped():
    inbox = Inbox()
    server = endpoint("server", "udpin:127.0.0.1:0", inbox)
    ts = asyncio.create_task(server.run())
    await server.ready.wait()
    ap = MavCodec(1, 1)
    good = ap.encode(ap.mav.heartbeat_encode(2, 3, 0, 4, 4))
    bad_crc = bytearray(good)
    bad_crc[-2] ^= 0x55
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for datagram in (b"\xde\xad\xbe\xef not mavlink", bytes(bad_crc), good[:6], good, good):
        s.sendto(datagram, ("127.0.0.1", server.bound_port))
    s.close()
    await inbox.wait_for(1)
    await asyncio.sleep(0.1)
    c = server.counters
    assert c.bad_crc + c.bad_data >= 2
    assert c.frames == len(inbox.msgs) >= 1
    ts.cancel()


async def test_tcpin_serves_several_clients():
    srv_in = Inbox()
    server = endpoint("server", "tcpin:127.0.0.1:0", srv_in, sysid=1, comp=1)
    ts = asyncio.create_task(server.run())
    await server.ready.wait()
    inboxes = [Inbox(), Inbox()]
    clients = [endpoint(f"c{i}", f"tcp:127.0.0.1:{server.bound_port}", inboxes[i]) for i in range(2)]
    tasks = [asyncio.create_task(c.run()) for c in clients]
    for c in clients:
        await c.ready.wait()
    for _ in range(50):
        if len(server._peers) == 2:
            break
        await asyncio.sleep(0.02)
    server.send(heartbeat(server))
    for box in inboxes:
        await box.wait_for(1)
    ts.cancel()
    for t in tasks:
        t.cancel()


def test_serial_device_that_does_not_exist_is_retried_not_fatal():
    async def go():
        ep = endpoint("serial", "/dev/does-not-exist,57600", Inbox(), reconnect_initial_s=0.05)
        task = asyncio.create_task(ep.run())
        await asyncio.sleep(0.3)
        assert ep.reconnects >= 2 and not ep.connected
        task.cancel()
    asyncio.run(go())


async def test_serial_link_over_a_pseudo_terminal():
    import os

    master, slave = os.openpty()
    inbox = Inbox()
    ep = endpoint("serial", f"{os.ttyname(slave)},115200", inbox)
    task = asyncio.create_task(ep.run())
    await ep.ready.wait()
    ap = MavCodec(1, 1)
    os.write(master, ap.encode(ap.mav.heartbeat_encode(2, 3, 0, 4, 4)))
    await inbox.wait_for(1)
    assert ep.send(heartbeat(ep))
    loop = asyncio.get_running_loop()
    data = await asyncio.wait_for(loop.run_in_executor(None, os.read, master, 1024), 2)
    assert MavCodec(1, 1).decode(data)[0].get_srcComponent() == 191
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    os.close(master), os.close(slave)
