"""Links by URL scheme: `await open_link("tcp:192.168.2.2:5760")`.

One table from scheme to class, so the autopilot, the simulator, replay and the
tools open every kind of link the same way, and a new kind is one entry.
"""

from __future__ import annotations

from typing import Any

from drivers.links.base import Link
from drivers.links.loopback import LoopbackHub
from drivers.links.url import ALL_SCHEMES, ConnectionUrl, LinkError, parse_url


def _link_class(scheme: str) -> type[Link]:
    # Imported on demand: a UDP-only run never loads pyserial.
    if scheme in ("udpin", "udpout"):
        from drivers.links.udp import UdpLink

        return UdpLink
    if scheme == "tcp":
        from drivers.links.tcp import TcpClientLink

        return TcpClientLink
    if scheme == "tcpin":
        from drivers.links.tcp import TcpServerLink

        return TcpServerLink
    if scheme == "pty":
        from drivers.links.pty import PtyLink

        return PtyLink
    if scheme == "serial":
        from drivers.links.serial import SerialLink

        return SerialLink
    raise LinkError(f"{scheme}: no such kind of link")


async def open_link(
    url: str | ConnectionUrl,
    *,
    supported: tuple[str, ...] = ALL_SCHEMES,
    loopback: LoopbackHub | None = None,
    **options: Any,
) -> Link:
    """Open the link `url` names; LinkError (one line) when it cannot be opened."""
    parsed = parse_url(url, supported) if isinstance(url, str) else url
    if parsed.scheme == "loopback":
        if loopback is None:
            raise LinkError(f"{parsed}: loopback links exist only inside one process (tests)")
        return loopback.open(parsed)
    return await _link_class(parsed.scheme).open(parsed, **options)
