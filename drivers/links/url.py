"""Connection URLs, as pymavlink and MAVProxy spell them.

- `udpin:HOST:PORT` (or `udp:HOST:PORT`, as pymavlink reads it) listens;
  `udpout:HOST:PORT` sends to a fixed address and hears only it;
- `tcp:HOST:PORT` connects to a server (and reconnects); `tcpin:HOST:PORT` is a
  server for several clients;
- `DEVICE:BAUD` is a serial port (`/dev/ttyUSB0:57600`, `/dev/serial/by-id/...:115200`,
  `COM3:57600`);
- `pty:PATH` makes a pseudo-terminal and links PATH to its serial side: the far
  end of a cable, for a simulated flight controller (POSIX);
- `loopback:NAME` is one end of an in-process pair (tests).
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.errors import JetpilotError

LISTENING_SCHEMES = ("udpin", "tcpin")
NETWORK_SCHEMES = ("udpin", "udpout", "tcpin", "tcp")
ALL_SCHEMES = (*NETWORK_SCHEMES, "serial", "pty", "loopback")


class LinkError(JetpilotError):
    """A link that cannot be used (bad URL, unknown kind, port not bindable); one line."""


@dataclass(frozen=True, slots=True)
class ConnectionUrl:
    scheme: str  # one of ALL_SCHEMES
    host: str = ""  # network schemes; the pair's name for loopback
    port: int = 0
    device: str = ""  # serial and pty
    baud: int = 0  # serial only

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"{self.device}:{self.baud}"
        if self.scheme == "pty":
            return f"pty:{self.device}"
        if self.scheme == "loopback":
            return f"loopback:{self.host}"
        return f"{self.scheme}:{self.host}:{self.port}"

    @property
    def listening(self) -> bool:
        return self.scheme in LISTENING_SCHEMES


def parse_url(text: str, supported: tuple[str, ...] = ALL_SCHEMES) -> ConnectionUrl:
    """Parse a connection string; LinkError names the problem in one line."""
    text = text.strip()
    if text.startswith("/") or text.upper().startswith("COM"):
        device, _, baud = text.rpartition(":")
        if not device or not baud.isdigit() or not 0 < int(baud) <= 10_000_000:
            raise LinkError(f"{text!r}: a serial link is DEVICE:BAUD, e.g. /dev/ttyUSB0:57600")
        url = ConnectionUrl("serial", device=device, baud=int(baud))
    elif text.startswith("pty:"):
        path = text.removeprefix("pty:")
        if not path:
            raise LinkError(f"{text!r}: a pseudo-terminal link is pty:PATH, e.g. pty:/tmp/fc")
        url = ConnectionUrl("pty", device=path)
    elif text.startswith("loopback:"):
        name = text.removeprefix("loopback:")
        if not name:
            raise LinkError(f"{text!r}: a loopback link is loopback:NAME")
        url = ConnectionUrl("loopback", host=name)
    else:
        scheme, sep, rest = text.partition(":")
        scheme = "udpin" if scheme == "udp" else scheme  # as pymavlink reads it
        host, sep2, port_text = rest.rpartition(":")
        if not sep or not sep2 or scheme not in NETWORK_SCHEMES:
            raise LinkError(
                f"{text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, "
                "tcp:HOST:PORT or DEVICE:BAUD"
            )
        # Port 0 asks the OS for a free port, which only makes sense when listening.
        lowest = 0 if scheme in LISTENING_SCHEMES else 1
        if not port_text.isdigit() or not lowest <= int(port_text) < 65536:
            raise LinkError(f"{text!r}: port must be {lowest}..65535, got {port_text!r}")
        if not host:
            raise LinkError(f"{text!r}: missing host")
        url = ConnectionUrl(scheme, host=host, port=int(port_text))
    if url.scheme not in supported:
        usable = ", ".join(supported)
        raise LinkError(f"{text!r}: a {url.scheme} link is not usable here ({usable})")
    return url
