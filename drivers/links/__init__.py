"""Links: the byte pipes under MAVLink and NMEA (UDP, TCP, serial, an in-process loopback).

The contract every link meets is in `drivers.links.base`; open one by URL with
`open_link`.
"""

from drivers.links.base import Backoff, Link, LinkStats, Peer
from drivers.links.loopback import Faults, LoopbackHub, LoopbackLink
from drivers.links.registry import open_link
from drivers.links.udp import (
    AdaptiveSpin,
    UdpLink,
    any_pending,
    let_the_loop_run,
    open_udp,
    spinning_pays,
)
from drivers.links.url import ALL_SCHEMES, ConnectionUrl, LinkError, parse_url

__all__ = [
    "ALL_SCHEMES",
    "AdaptiveSpin",
    "Backoff",
    "ConnectionUrl",
    "Faults",
    "Link",
    "LinkError",
    "LinkStats",
    "LoopbackHub",
    "LoopbackLink",
    "Peer",
    "UdpLink",
    "any_pending",
    "let_the_loop_run",
    "open_link",
    "open_udp",
    "parse_url",
    "spinning_pays",
]
