"""Property tests of ``parse_url``: any string is an ``Endpoint`` or a one-line ``LinkUrlError``, never another
exception; what it accepts is a host the socket layer takes (an IP address or an ASCII host name) and a port
in 1..65535; and every valid URL round-trips to the parts it was made of."""

from __future__ import annotations

import ipaddress

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlift.link.urls import Endpoint, LinkUrlError, parse_url

SETTINGS = settings(max_examples=max(200, settings().max_examples), deadline=None)

label = st.from_regex(r"[A-Za-z0-9]([A-Za-z0-9-]{0,20}[A-Za-z0-9])?", fullmatch=True)
hostnames = st.lists(label, min_size=1, max_size=4).map(".".join)
ipv4 = st.ip_addresses(v=4).map(str)
ipv6 = st.ip_addresses(v=6).map(str)
ports = st.integers(1, 65535)
# Pieces a hostile or careless user types: other digits, signs, blanks, brackets, separators.
odd = st.sampled_from(["", ":", "::", "[", "]", "/", "-", "+1", " 1", "1 ", "0", "65536", "²", "١٤٥٤٠", "٣",
                       "0x10", "1e3", "ü", "ß.de", "a..b", "-a", "é" * 70, "%20", "\x00", "localhost"])  # fmt: skip
chunks = st.one_of(odd, st.text(max_size=8), hostnames, ipv4, ports.map(str))
hostile = st.builds(lambda parts: "".join(parts), st.lists(chunks, max_size=6)) | st.text(max_size=60)
schemes = st.sampled_from(["udpin", "udpout", "udp", "tcp", "serial", "UDPIN", "ftp", ""])


def _checked(text: str) -> Endpoint | None:
    try:
        ep = parse_url(text)
    except LinkUrlError as exc:
        assert "\n" not in str(exc) and str(exc), exc
        return None
    assert ep.url == text and ep.kind in ("udpin", "udpout", "tcp", "serial")
    if ep.kind == "serial":
        assert ep.device and ep.baud > 0
        return ep
    assert 1 <= ep.port <= 65535 and ep.host.isascii() and "\x00" not in ep.host
    try:
        ipaddress.ip_address(ep.host)
    except ValueError:
        assert ep.host == "localhost" or all(0 < len(lab) <= 63 for lab in ep.host.split(".")), ep.host
    return ep


@SETTINGS
@given(text=hostile)
def test_any_string_is_an_endpoint_or_a_one_line_error(text: str) -> None:
    _checked(text)


@SETTINGS
@given(scheme=schemes, host=st.one_of(hostnames, ipv4, ipv6.map(lambda h: f"[{h}]"), chunks), port=chunks)
def test_any_scheme_host_and_port_is_an_endpoint_or_a_one_line_error(scheme: str, host: str, port: str) -> None:
    _checked(f"{scheme}://{host}:{port}")
    _checked(f"serial://{host}:{port}")


@SETTINGS
@given(kind=st.sampled_from(["udpin", "udpout", "tcp"]), host=st.one_of(hostnames, ipv4, ipv6), port=ports)
def test_a_valid_url_round_trips(kind: str, host: str, port: int) -> None:
    text = f"{kind}://{'[' + host + ']' if ':' in host else host}:{port}"
    ep = _checked(text)
    assert ep is not None and (ep.kind, ep.host, ep.port) == (kind, host, port)
    assert parse_url(ep.url) == ep


@SETTINGS
@given(device=st.from_regex(r"/dev/[A-Za-z0-9_]{1,12}", fullmatch=True), baud=st.integers(1, 4_000_000))
def test_a_valid_serial_url_round_trips(device: str, baud: int) -> None:
    ep = _checked(f"serial://{device}:{baud}")
    assert ep is not None and (ep.device, ep.baud) == (device, baud)


def test_non_ascii_digits_are_not_a_port_or_a_baud() -> None:
    # Regression: str.isdigit() says yes to "²" (then int() raised a bare ValueError) and to "١٤٥٤٠".
    for text in ("udpin://0.0.0.0:²", "udpin://0.0.0.0:١٤٥٤٠", "serial:///dev/ttyACM0:²", "tcp://host:５７６０"):
        assert _checked(text) is None, text


def test_a_host_the_socket_layer_would_choke_on_is_a_url_error() -> None:
    # Regression: a 64-character label reached getaddrinfo and came back as a bare UnicodeError.
    from mavlift.link.transport import LinkError, MavlinkLink

    for text in (f"udpout://{'a' * 64}:14540", "udpout://ü:14540", "tcp://a..b:5760"):
        assert _checked(text) is None, text
        with pytest.raises((LinkUrlError, LinkError)):
            MavlinkLink(text)
