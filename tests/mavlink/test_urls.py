"""--vehicle URL parsing: the four schemes map onto mavutil.mavlink_connection arguments; all else is a ValueError."""

from __future__ import annotations

import pytest

from mass_fleet.mavlink.urls import parse_vehicle_url


@pytest.mark.parametrize(("url", "device", "kwargs"), [
    ("udpin://127.0.0.1:14541", "udpin:127.0.0.1:14541", {}),
    ("udpin://0.0.0.0:24600", "udpin:0.0.0.0:24600", {}),
    ("udpout://203.0.113.7:24580", "udpout:203.0.113.7:24580", {}),
    ("tcp://localhost:25760", "tcp:localhost:25760", {"autoreconnect": False, "retries": 0}),
    ("serial:///dev/ttyACM0:921600", "/dev/ttyACM0", {"baud": 921600}),
    ("serial:///dev/serial/by-id/usb-PX4:57600", "/dev/serial/by-id/usb-PX4", {"baud": 57600}),
    ("serial:///dev/ttyUSB1", "/dev/ttyUSB1", {"baud": 921600}),
])
def test_that_supported_urls_map_to_pymavlink_arguments(url: str, device: str, kwargs: dict) -> None:
    parsed = parse_vehicle_url(url)
    assert parsed.pymavlink_device() == device
    assert parsed.pymavlink_kwargs() == kwargs
    assert parsed.text == url


def test_that_fields_are_parsed() -> None:
    u = parse_vehicle_url("udpout://192.0.2.5:18570")
    assert (u.scheme, u.host, u.port, u.is_stream) == ("udpout", "192.0.2.5", 18570, False)
    s = parse_vehicle_url("serial:///dev/ttyS3:115200")
    assert (s.scheme, s.device, s.baud, s.is_stream) == ("serial", "/dev/ttyS3", 115200, True)


@pytest.mark.parametrize(("url", "why"), [
    ("udp://:24540", "unknown scheme 'udp'"),
    ("tcpin://0.0.0.0:25760", "unknown scheme 'tcpin'"),
    ("127.0.0.1:24540", "missing scheme"),
    ("udpin:127.0.0.1:24540", "missing scheme"),
    ("udpin://127.0.0.1", "missing HOST:PORT"),
    ("udpin://:24540", "missing HOST:PORT"),
    ("udpin://127.0.0.1:0", "outside 1..65535"),
    ("udpout://127.0.0.1:70000", "outside 1..65535"),
    ("tcp://127.0.0.1:http", "not a number"),
    ("udp://:24540@localhost:24580", "unknown scheme"),
    ("udpin://127.0.0.1:24540/x", "only HOST:PORT"),
    ("udpin://[::1]:24540", "not a hostname or IPv4"),
    ("serial://dev/ttyACM0", "absolute path"),
    ("serial:///dev/ttyACM0:fast", "baud rate 'fast'"),
    ("serial:///dev/ttyACM0:0", "baud rate '0'"),
    ("serial:///:921600", "missing serial device"),
])
def test_that_bad_urls_raise_value_error_naming_the_url(url: str, why: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_vehicle_url(url)
    assert repr(url) in str(info.value)
    assert why in str(info.value)
