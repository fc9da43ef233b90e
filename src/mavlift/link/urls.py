"""MAVSDK-style connection URLs -> endpoints, with one-line errors.

Accepted (as MAVSDK documents them): ``udpin://HOST:PORT`` (listen; reply to whoever talks),
``udpout://HOST:PORT`` (send to that address from an ephemeral port), ``tcp://HOST:PORT`` (connect, client),
``serial:///dev/ttyACM0:57600`` (device and baud). The legacy ``udp://:14540`` means ``udpin://0.0.0.0:14540``.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from typing import Literal

from mavlift.errors import MavliftError

Kind = Literal["udpin", "udpout", "tcp", "serial"]


class LinkUrlError(MavliftError, ValueError):
    """A URL that cannot be a vehicle link; ``str()`` is one line naming the URL and the problem."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed link URL. ``host``/``port`` for the network kinds, ``device``/``baud`` for serial."""

    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    url: str = ""

    def __str__(self) -> str:
        return self.url


def _digits(text: str) -> bool:
    # str.isdigit() also says yes to "²" (int() then raises) and to other scripts' digits. Regression.
    return text.isascii() and text.isdigit()


def _port(url: str, text: str) -> int:
    if not _digits(text):
        raise LinkUrlError(f"{url!r}: port must be a number, got {text!r}")
    port = int(text)
    if not 0 < port < 65536:
        raise LinkUrlError(f"{url!r}: port must be in 1..65535, got {port}")
    return port


def _host(url: str, text: str, *, listen: bool) -> str:
    if not text:
        if listen:
            return "0.0.0.0"
        raise LinkUrlError(f"{url!r}: a host is needed")
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    try:
        ipaddress.ip_address(text)
        return text
    except ValueError:
        pass
    labels = text.split(".")
    # RFC 1123 names, ASCII only. Regression: a label over 63 characters passed here and then failed in the
    # socket layer with a bare UnicodeError ("label too long") instead of this one-line message.
    if text.isascii() and all(0 < len(lab) <= 63 and lab.replace("-", "").isalnum() for lab in labels):
        return text
    raise LinkUrlError(f"{url!r}: {text!r} is not a host name or address")


def parse_url(url: str) -> Endpoint:
    """Parse a MAVSDK-style URL; raises LinkUrlError with a one-line message."""
    if not isinstance(url, str) or "://" not in url:
        raise LinkUrlError(f"{url!r}: not a link URL (expected udpin://HOST:PORT, udpout://HOST:PORT, "
                           "tcp://HOST:PORT or serial:///dev/DEVICE:BAUD)")  # fmt: skip
    scheme, rest = url.split("://", 1)
    scheme = scheme.lower()
    if scheme == "serial":
        if ":" not in rest:
            raise LinkUrlError(f"{url!r}: serial needs DEVICE:BAUD, e.g. serial:///dev/ttyACM0:57600")
        device, baud_text = rest.rsplit(":", 1)
        if not device.startswith("/") and not device.upper().startswith("COM"):
            raise LinkUrlError(f"{url!r}: serial device must be a path like /dev/ttyACM0")
        if not _digits(baud_text) or int(baud_text) <= 0:
            raise LinkUrlError(f"{url!r}: baud must be a positive number, got {baud_text!r}")
        return Endpoint("serial", device=device, baud=int(baud_text), url=url)
    if scheme not in ("udpin", "udpout", "udp", "tcp"):
        raise LinkUrlError(f"{url!r}: unknown scheme {scheme!r} (use udpin, udpout, tcp or serial)")
    if "/" in rest or ":" not in rest:
        raise LinkUrlError(f"{url!r}: expected {scheme}://HOST:PORT")
    host_text, port_text = rest.rsplit(":", 1)
    kind: Kind = "udpin" if scheme in ("udpin", "udp") else scheme  # type: ignore[assignment]
    host = _host(url, host_text, listen=kind == "udpin")
    return Endpoint(kind, host=host, port=_port(url, port_text), url=url)
