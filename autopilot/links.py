"""The autopilot's links: ground stations and the simulator, each a UDP endpoint.

A link owns its socket, its MAVLink parser and the counters of what it had to
drop; every packet in and out goes to the tlog. The links only move bytes and
messages: what a message means is decided by `GcsServer` and `Vehicle`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from drivers.links import UdpLink
from drivers.mavlink import Encoder, MAVLinkMessage, Parser, RawPacket

LogSink = Callable[[bytes], None]
# Under a 1500-byte Ethernet MTU with IP and UDP headers: batches never fragment.
DATAGRAM_BYTES = 1400


class MavLink:
    """One MAVLink 2 link over UDP, logging every packet both ways."""

    def __init__(
        self,
        name: str,
        endpoint: UdpLink,
        encoder: Encoder,
        log: LogSink,
        log_all: Callable[[Sequence[bytes]], None] | None = None,
    ) -> None:
        """`log_all`, when given, logs the packets of one datagram in one call."""
        self.name = name
        self.endpoint = endpoint
        self.parser = Parser()
        self._encoder = encoder
        self._log = log
        self._log_all = log_all

    def send(self, msg: MAVLinkMessage) -> None:
        packet = self._encoder.encode(msg)
        self._log(packet)
        self.endpoint.send(packet)

    def send_all(self, messages: Sequence[MAVLinkMessage]) -> None:
        """Several messages in as few datagrams as fit under `DATAGRAM_BYTES` each.

        A datagram costs a system call and a wake-up of the peer whatever its size,
        and every MAVLink receiver parses all the packets of a datagram.
        """
        encode = self._encoder.encode
        log = self._log
        batch: list[bytes] = []
        size = 0
        for msg in messages:
            packet = encode(msg)
            log(packet)
            if batch and size + len(packet) > DATAGRAM_BYTES:
                self.endpoint.send(b"".join(batch))
                batch, size = [], 0
            batch.append(packet)
            size += len(packet)
        if batch:
            self.endpoint.send(b"".join(batch))

    def send_packet(self, packet: bytes) -> None:
        self._log(packet)
        self.endpoint.send(packet)

    def decode(self, datagram: bytes) -> list[MAVLinkMessage]:
        messages = self.parser.feed(datagram)
        for msg in messages:
            self._log(bytes(msg.get_msgbuf()))
        return messages

    def decode_raw(self, datagram: bytes) -> list[RawPacket]:
        """The datagram's packets, not logged yet: `answer` or `log_received` logs them."""
        return self.parser.feed_raw(datagram)

    def answer(self, received: Sequence[RawPacket], reply: bytes) -> None:
        """Send `reply` to packets from `decode_raw`, then log them and it, in that order.

        The peer waits for the reply, not for the log.
        """
        self.endpoint.send(reply)
        self.log_received(received)
        self._log(reply)

    def log_received(self, received: Sequence[RawPacket]) -> None:
        if self._log_all is not None:
            self._log_all([raw.buf for raw in received])
        else:
            for raw in received:
                self._log(raw.buf)

    @property
    def bad_packets(self) -> int:
        return self.parser.stats.bad_total

    def close(self) -> None:
        self.endpoint.close()
