"""MAVLink 2 signing through the real process, with pymavlink clients (issue 12, item 2).

The autopilot listens on one link (`udpin`) marked signed and trusted; two
pymavlink clients (`mavutil`, as MAVProxy builds on) speak to it, the test
stepping the lockstep simulator. Before a key everything is taken; after a
SETUP_SIGNING from the trusted link: signed packets with the key are taken,
unsigned ones (but heartbeats), badly signed and replayed ones are dropped,
counted and said once; the key and its timestamp survive a restart; a key
given with --signing-key works the same; SETUP_SIGNING on an untrusted link is
refused. MAVProxy's own `signing setup` is in tests/test_mavproxy.py. Cost:
about 12 s (four starts of the process).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from autopilot_harness import QUICK_WATCHDOG_TOML, Autopilot, free_udp_port, statustexts
from pymavlink import mavutil

from autopilot.signing import SIGNING_FILE
from drivers.mavlink.signing import unix_to_timestamp

pytestmark = pytest.mark.timeout(180)
KEY = hashlib.sha256(b"the owner's passphrase").digest()
OTHER_KEY = hashlib.sha256(b"somebody else's").digest()


class Client:
    """A pymavlink ground station on the autopilot's listening link."""

    def __init__(self, port: int, sysid: int) -> None:
        # MAVLink 2 from the first packet (mavutil switches only after hearing one, and then
        # for the whole process, through this same variable).
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")
        self.conn: Any = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}",
            source_system=sysid,
            source_component=190,
            dialect="ardupilotmega",
        )
        self.inbox: list[Any] = []
        self.sent: list[bytes] = []
        self.conn.mav.robust_parsing = True  # a packet it cannot check is skipped, not raised

    def send(self, msg: Any) -> bytes:
        buf = msg.pack(self.conn.mav)
        self.conn.mav.seq = (self.conn.mav.seq + 1) % 256
        self.conn.write(buf)
        self.sent.append(buf)
        return bytes(buf)

    def drain(self) -> None:
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            if msg.get_type() != "BAD_DATA":
                self.inbox.append(msg)

    def sign(self, key: bytes) -> None:
        self.conn.setup_signing(key, sign_outgoing=True)

    def close(self) -> None:
        self.conn.close()


def wait(
    ap: Autopilot, clients: list[Client], done: Callable[[], bool], timeout_s: float = 3.0
) -> bool:
    """Step the simulator and read the clients until `done` or the deadline."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ap.step()
        for client in clients:
            client.drain()
        if done():
            return True
    return False


def echoes(client: Client, name: str) -> list[float]:
    return [m.param_value for m in client.inbox if m.get_type() == "PARAM_VALUE"
            and m.param_id == name]  # fmt: skip


def param_set(client: Client, name: str, value: float) -> bytes:
    return client.send(client.conn.mav.param_set_encode(1, 1, name.encode(), value, 9))


def heartbeat(client: Client) -> bytes:
    return client.send(client.conn.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))


def boat(tmp_path: Path, run: str, port: int, extra: list[str] | None = None) -> Autopilot:
    url = f"udpin:127.0.0.1:{port}"
    config = QUICK_WATCHDOG_TOML.replace(
        "[links]\n", f'[links]\nsigned = ["{url}"]\ntrusted = ["{url}"]\n'
    )
    ap = Autopilot(
        tmp_path / run,
        ["--state-dir", str(tmp_path / "state"), *(extra or [])],
        config_text=config,
        gcs_url=url,
    )
    ap.sync()
    return ap


def test_setup_signing_then_only_signed_packets_are_taken(tmp_path: Path) -> None:
    port = free_udp_port()
    with boat(tmp_path, "first", port) as ap:
        owner, other = Client(port, 255), Client(port, 254)
        clients = [owner, other]
        try:
            heartbeat(owner), heartbeat(other)
            assert wait(ap, clients, lambda: owner.inbox != [] and other.inbox != [])
            param_set(other, "WP_SPEED", 1.7)  # no key yet: the link is open
            assert wait(
                ap, clients, lambda: any(abs(v - 1.7) < 1e-6 for v in echoes(other, "WP_SPEED"))
            )
            start = unix_to_timestamp(time.time())
            owner.send(owner.conn.mav.setup_signing_encode(1, 1, list(KEY), start))
            owner.sign(KEY)
            assert wait(ap, clients, lambda: "Signing key set" in " ".join(texts(owner)))
            param_set(owner, "WP_SPEED", 2.1)  # signed with the key: taken
            assert wait(
                ap, clients, lambda: any(abs(v - 2.1) < 1e-6 for v in echoes(owner, "WP_SPEED"))
            )
            signed = owner.sent[-1]
            param_set(other, "WP_SPEED", 0.5)  # unsigned: dropped
            other.conn.write(signed)  # a replay of the owner's packet from elsewhere
            forged = Client(port, 253)
            clients.append(forged)
            forged.sign(OTHER_KEY)
            param_set(forged, "WP_SPEED", 0.6)  # signed with another key
            heartbeat(other)  # unsigned heartbeats still pass (a station that cannot sign)
            kinds = ("unsigned", "replayed", "bad signature")
            assert wait(ap, clients, lambda: all(k in " ".join(texts(owner)) for k in kinds))
            assert not any(
                abs(v - 0.5) < 1e-6 or abs(v - 0.6) < 1e-6 for v in echoes(owner, "WP_SPEED")
            )
            param_set(owner, "WP_RADIUS", 3.0)
            assert wait(ap, clients, lambda: echoes(owner, "WP_RADIUS") != [])
            assert all(m._signed for m in owner.inbox[-3:])  # our side signs on this link
            assert ap.stop() == 0, ap.stderr
        finally:
            for client in clients:
                client.close()
    summary = ap.summary()
    bad = summary["bad_packets"]["gcs0"]
    assert bad.get("unsigned", 0) >= 1 and bad.get("replayed") == 1 and bad.get("signature") == 1
    said = [t for t in statustexts(owner.inbox) if "dropping" in t]
    assert len(said) == len(set(said)) == 3  # each kind said once
    kept = json.loads((tmp_path / "state" / SIGNING_FILE).read_text())
    assert kept["key"] == KEY.hex() and kept["timestamp"] > start
    assert (tmp_path / "state" / SIGNING_FILE).stat().st_mode & 0o777 == 0o600

    # The key and its timestamp outlive the process.
    with boat(tmp_path, "second", port) as ap:
        owner, other = Client(port, 255), Client(port, 254)
        try:
            owner.sign(KEY)
            heartbeat(owner), heartbeat(other)
            param_set(other, "WP_SPEED", 0.7)
            param_set(owner, "WP_SPEED", 2.3)
            assert wait(
                ap,
                [owner, other],
                lambda: any(abs(v - 2.3) < 1e-6 for v in echoes(owner, "WP_SPEED")),
            )
            assert not any(abs(v - 0.7) < 1e-6 for v in echoes(owner, "WP_SPEED"))
            assert ap.stop() == 0
        finally:
            owner.close(), other.close()


def texts(client: Client) -> list[str]:
    return statustexts(client.inbox)


def test_a_key_file_and_an_untrusted_link(tmp_path: Path) -> None:
    key_file = tmp_path / "boat.key"
    key_file.write_text(KEY.hex() + "\n")
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    config = QUICK_WATCHDOG_TOML.replace("[links]\n", f'[links]\nsigned = ["{url}"]\n')
    with Autopilot(
        tmp_path / "run", ["--state-dir", str(tmp_path / "state"), "--signing-key", str(key_file)],
        config_text=config, gcs_url=url,
    ) as ap:  # fmt: skip
        ap.sync()
        owner, other = Client(port, 255), Client(port, 254)
        try:
            owner.sign(KEY)
            heartbeat(owner), heartbeat(other)
            other.send(other.conn.mav.setup_signing_encode(1, 1, list(OTHER_KEY), 1))
            param_set(owner, "WP_SPEED", 2.2)
            assert wait(
                ap,
                [owner, other],
                lambda: any(abs(v - 2.2) < 1e-6 for v in echoes(owner, "WP_SPEED")),
            )
            # SETUP_SIGNING from the unsigned stranger never got past the codec; signed by the
            # owner on this untrusted link, it is refused by the server and said.
            owner.send(owner.conn.mav.setup_signing_encode(1, 1, list(OTHER_KEY), 1))
            assert wait(ap, [owner], lambda: any("not a trusted link" in t for t in texts(owner)))
            param_set(owner, "WP_RADIUS", 2.5)  # the key from the file still holds
            assert wait(ap, [owner], lambda: echoes(owner, "WP_RADIUS") != [])
            assert ap.stop() == 0
        finally:
            owner.close(), other.close()
    assert "signing: key from --signing-key" in ap.stderr
    with Autopilot(
        tmp_path / "bad", ["--signing-key", str(tmp_path / "nope.key")], config_text=config,
        gcs_url=url,
    ) as ap:  # fmt: skip
        assert ap.process.wait(timeout=20) == 2
        _out, err = ap.process.communicate()
    assert err.strip().endswith("nope.key: no such file") and len(err.strip().splitlines()) == 1
