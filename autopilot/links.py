"""A ground-station link: MAVLink 2 over any `drivers.links.Link`, logged both ways.

It owns the link, a parser per peer (a byte stream from a TCP client or a serial
radio may cut a packet anywhere; two TCP clients' streams must not mix), its
encoder (one per link: each link signs, or not, on its own) and the counters of
what it dropped. Every packet in and out goes to the tlog. What a message means
is decided by `GcsServer` and `Vehicle`; whether a packet is signed well
enough, by the parsers, with the key `use_signing` gives them (which links
require it is autopilot/signing.py's decision).

A byte budget keeps a slow link (a 57600-baud telemetry radio) usable: the
streamed telemetry is thinned, lowest priority first, while the link is over
its budget; heartbeats, command acks, parameters, mission traffic and text
always go. What is dropped is counted per message and said once per message.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.links import Link, Peer
from drivers.mavlink import Encoder, MAVLinkMessage, Parser, Signing

LogSink = Callable[[bytes], None]
# Under a 1500-byte Ethernet MTU with IP and UDP headers: batches never fragment.
DATAGRAM_BYTES = 1400
# 8N1 serial: ten bits on the wire per byte; keep a tenth in hand for the radio's framing.
SERIAL_BITS_PER_BYTE = 10
SERIAL_USABLE = 0.9

# Streamed telemetry a slow link may thin, the first dropped first. Anything else (HEARTBEAT,
# COMMAND_ACK, PARAM_VALUE, MISSION_* replies, STATUSTEXT...) is never dropped.
DROP_ORDER: tuple[int, ...] = (
    mav.MAVLINK_MSG_ID_SYSTEM_TIME,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS,
    mav.MAVLINK_MSG_ID_HOME_POSITION,
    mav.MAVLINK_MSG_ID_VFR_HUD,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT,
    mav.MAVLINK_MSG_ID_SYS_STATUS,
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
)
_RANK = {msg_id: rank for rank, msg_id in enumerate(DROP_ORDER)}


class ByteBudget:
    """A token bucket of `bytes_per_s`, one second deep, on the monotonic clock.

    A droppable message of rank r goes only while the bucket holds more than its
    reserve, which is largest for the first-dropped: as the link fills up the lowest
    priorities stop first and the highest last. Protected messages always go and may
    take the bucket below zero (down to one second's debt), which holds the droppable
    ones back until it has refilled.
    """

    def __init__(self, bytes_per_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.bytes_per_s = bytes_per_s
        self._clock = clock
        self._tokens = bytes_per_s
        self._at = clock()
        n = len(DROP_ORDER)
        self._reserve = [bytes_per_s * 0.5 * (n - rank) / n for rank in range(n)]

    def allows(self, msg_id: int, size: int) -> bool:
        now = self._clock()
        capacity = self.bytes_per_s
        self._tokens = min(capacity, self._tokens + (now - self._at) * capacity)
        self._at = now
        rank = _RANK.get(msg_id)
        if rank is not None and self._tokens - size < self._reserve[rank]:
            return False
        self._tokens = max(-capacity, self._tokens - size)
        return True


class MavLink:
    """One MAVLink 2 ground-station link, logging every packet both ways."""

    def __init__(
        self,
        name: str,
        link: Link,
        encoder: Encoder,
        log: LogSink,
        bytes_per_s: float | None = None,
    ) -> None:
        """`bytes_per_s`: the budget; None takes a serial link's from its baud rate and
        leaves other links unlimited; 0 is unlimited."""
        self.name = name
        self.link = link
        self._encoder = encoder
        self._log = log
        self._parsers: dict[Peer, Parser] = {}
        if bytes_per_s is None and link.url.scheme == "serial":
            bytes_per_s = link.url.baud / SERIAL_BITS_PER_BYTE * SERIAL_USABLE
        self.budget = ByteBudget(bytes_per_s) if bytes_per_s else None
        self.dropped: dict[str, int] = {}
        self.events: list[str] = []
        self._signing: Signing | None = None
        self._require_signed = False

    def use_signing(self, signing: Signing | None, required: bool, link_id: int) -> None:
        """Check signed packets with `signing` (None: no key); with `required`, refuse
        unsigned ones (but heartbeats and radio status) and sign what goes out."""
        self._signing = signing
        self._require_signed = required
        self._encoder.sign_with(signing if required else None, link_id)
        for parser in self._parsers.values():
            parser.use_signing(signing, required)

    @property
    def url(self) -> str:
        return str(self.link.url)

    # --- out ---------------------------------------------------------------------------------

    def send(self, msg: MAVLinkMessage) -> None:
        self.send_all([msg])

    def send_all(self, messages: Sequence[MAVLinkMessage]) -> None:
        """Several messages in as few writes as fit under `DATAGRAM_BYTES` each.

        A datagram costs a system call and a wake-up of the peer whatever its size,
        and every MAVLink receiver parses all the packets of a datagram.
        """
        encode = self._encoder.encode
        log = self._log
        budget = self.budget
        batch: list[bytes] = []
        size = 0
        for msg in messages:
            packet = encode(msg)
            if budget is not None and not budget.allows(msg.get_msgId(), len(packet)):
                self._note_dropped(msg)
                continue
            log(packet)
            if batch and size + len(packet) > DATAGRAM_BYTES:
                self.link.send(b"".join(batch))
                batch, size = [], 0
            batch.append(packet)
            size += len(packet)
        if batch:
            self.link.send(b"".join(batch))

    def _note_dropped(self, msg: MAVLinkMessage) -> None:
        name = msg.get_type()
        if name not in self.dropped:
            assert self.budget is not None
            self.events.append(
                f"{self.name} ({self.url}): over its {self.budget.bytes_per_s:.0f} B/s budget, "
                f"thinning {name}"
            )
        self.dropped[name] = self.dropped.get(name, 0) + 1

    # --- in ----------------------------------------------------------------------------------

    async def receive(self) -> tuple[list[MAVLinkMessage], Peer] | None:
        """The messages of the next chunk and the peer they came from; None once closed."""
        got = await self.link.recv_from()
        if got is None:
            return None
        data, peer = got
        parser = self._parsers.get(peer)
        if parser is None:
            parser = self._parsers[peer] = Parser(
                stream=self.link.stream, signing=self._signing, require_signed=self._require_signed
            )
        messages = parser.feed(data)
        for msg in messages:
            self._log(bytes(msg.get_msgbuf()))
        return messages, peer

    @property
    def bad_packets(self) -> dict[str, int]:
        bad: dict[str, int] = {}
        for parser in self._parsers.values():
            for kind, count in parser.stats.bad.items():
                bad[kind] = bad.get(kind, 0) + count
        return bad

    def bad_counts(self) -> dict[str, int]:
        return self.bad_packets

    def take_events(self) -> list[str]:
        events, self.events = [*self.events, *self.link.take_events()], []
        return events

    def close(self) -> None:
        self.link.close()
