import pytest

from daa_service.link.connstr import ConnectionStringError, LinkKind, parse_connection_string as parse


@pytest.mark.parametrize("text, kind, host, port", [
    ("udpin:0.0.0.0:14550", LinkKind.UDP_IN, "0.0.0.0", 14550),
    ("udpout:127.0.0.1:14550", LinkKind.UDP_OUT, "127.0.0.1", 14550),
    ("tcp:127.0.0.1:5760", LinkKind.TCP, "127.0.0.1", 5760),
    ("tcpin:127.0.0.1:0", LinkKind.TCP_IN, "127.0.0.1", 0),
    ("TCP:localhost:5762", LinkKind.TCP, "localhost", 5762),
])
def test_network_strings(text, kind, host, port):
    spec = parse(text)
    assert (spec.kind, spec.host, spec.port) == (kind, host, port)


def test_serial_as_mavproxy_writes_it():
    spec = parse("/dev/ttyUSB0,921600")
    assert (spec.kind, spec.device, spec.baud) == (LinkKind.SERIAL, "/dev/ttyUSB0", 921600)
    assert str(spec) == "/dev/ttyUSB0,921600"


@pytest.mark.parametrize("text", ["", "udp:1.2.3.4:5", "tcp:host", "tcp::5760", "tcp:h:99999", "tcp:h:x",
                                  "/dev/ttyS0,fast", "udpout:127.0.0.1:0"])
def test_bad_strings(text):
    with pytest.raises(ConnectionStringError):
        parse(text)
