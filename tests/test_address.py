"""The link address grammar."""

from __future__ import annotations

import pytest

from onboard.autopilot.address import Address, AddressError, parse_address
from onboard.errors import LinkError


@pytest.mark.parametrize(
    ("text", "expected", "device", "mavsdk"),
    [
        ("udp:127.0.0.1:14540", Address("udpin", "127.0.0.1", 14540), "udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"),
        ("udpin:0.0.0.0:14550", Address("udpin", "0.0.0.0", 14550), "udpin:0.0.0.0:14550", "udpin://0.0.0.0:14550"),
        ("udp://:14540", Address("udpin", "0.0.0.0", 14540), "udpin:0.0.0.0:14540", "udpin://0.0.0.0:14540"),
        ("udpout:10.0.0.2:14580", Address("udpout", "10.0.0.2", 14580), "udpout:10.0.0.2:14580", "udpout://10.0.0.2:14580"),
        ("tcp:127.0.0.1:5760", Address("tcp", "127.0.0.1", 5760), "tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("tcpin:0.0.0.0:5770", Address("tcpin", "0.0.0.0", 5770), "tcpin:0.0.0.0:5770", "tcpin://0.0.0.0:5770"),
        ("/dev/ttyUSB0:57600", Address("serial", "/dev/ttyUSB0", 57600), "/dev/ttyUSB0", "serial:///dev/ttyUSB0:57600"),
        ("COM3:115200", Address("serial", "COM3", 115200), "COM3", "serial://COM3:115200"),
    ],
)
def test_good_addresses(text: str, expected: Address, device: str, mavsdk: str) -> None:
    a = parse_address(text)
    assert a == expected
    assert a.pymavlink_device() == device
    assert a.mavsdk_url() == mavsdk


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "empty"),
        ("bogus:1.2.3.4:5", "unknown link address"),
        ("127.0.0.1:14540", "unknown link address"),
        ("udp:127.0.0.1", "no port"),
        ("udp:127.0.0.1:abc", "not a number"),
        ("tcp:127.0.0.1:70000", "outside 1..65535"),
        ("tcp:bad host:5760", "bad host"),
        ("/dev/ttyUSB0", "needs a baud rate"),
    ],
)
def test_bad_addresses_say_what_is_wrong(text: str, fragment: str) -> None:
    with pytest.raises(AddressError, match=fragment) as info:
        parse_address(text)
    assert isinstance(info.value, LinkError)


def test_the_explicit_serial_form_is_the_ground_links_form() -> None:
    """One grammar: ``serial:DEVICE:BAUD`` names the same port for an autopilot and a ground link."""
    from onboard.link.links import parse_ground_link

    a = parse_address("serial:/dev/ttyUSB0:57600")
    assert (a.scheme, a.host, a.port) == ("serial", "/dev/ttyUSB0", 57600)
    assert parse_address("serial:///dev/ttyS1:115200").host == "/dev/ttyS1"
    g = parse_ground_link("serial:/dev/ttyUSB0:57600")
    assert (g.scheme, g.host, g.port) == ("serial", "/dev/ttyUSB0", 57600)
    for text in ("udpin:0.0.0.0:14550", "udpout:10.0.0.2:14550", "tcp:127.0.0.1:5760"):
        a, g = parse_address(text), parse_ground_link(text)
        assert (a.scheme, a.host, a.port) == (g.scheme, g.host, g.port)
