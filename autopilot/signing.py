"""MAVLink 2 signing for the ground-station links: the key, who may set it, which links need it.

One key for the boat, as ArduPilot has (drivers/mavlink/signing.py checks and
signs with it). Where it comes from, highest first: `--signing-key FILE` (the
32 bytes as 64 hex digits, what MAVProxy's `signing setup PASSPHRASE` derives
with SHA-256), then the key a ground station sent with SETUP_SIGNING, kept in
the state folder (`signing.json`, mode 0600, written atomically).

- `[links] signed`: the links that, once a key exists, take only signed
  packets (HEARTBEAT and RADIO_STATUS may still come unsigned, as ArduPilot lets
  a radio's own packets through) and sign what they send. Other links stay
  open to ground stations that cannot sign (QGroundControl, MAVSDK): a signed
  packet there is checked, an unsigned one taken.
- `[links] trusted`: the links where SETUP_SIGNING is accepted (a USB cable, a
  link only the owner can reach). On any other link it is refused, counted
  and said: whoever could reach such a link could otherwise lock the owner out.
- The timestamp: ours never goes back. It starts a minute past the one kept
  (as ArduPilot: with a save every 30 s no packet of the last run can be
  replayed), follows the host's clock and the newest packet accepted, and is
  saved every 30 s and on the way out.

Every signing refusal the codec counts (unsigned, bad signature, replayed) is
said once per link and kind (`take_events`); the counts are in the summary's
`bad_packets`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from autopilot.state import StateDir
from autopilot.storage import read_with_backup
from drivers.errors import JetpilotError
from drivers.mavlink import SIGNING_REFUSALS, Signing
from drivers.mavlink.signing import KEY_LEN, TICKS_PER_S, key_from_hex

SIGNING_FILE = "signing.json"
SIGNING_FORMAT = "jetpilot-signing"
SAVE_PERIOD_S = 30.0
RESTART_MARGIN_TICKS = 60 * TICKS_PER_S  # ArduPilot starts a minute past the kept timestamp


class SigningKeyError(JetpilotError, ValueError):
    """A key file that cannot be used; the message is one line."""


def read_key_file(path: str | Path) -> bytes:
    """`--signing-key FILE`: 64 hex digits (whitespace around them is fine)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise SigningKeyError(f"--signing-key {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else "not hex text"
        raise SigningKeyError(f"--signing-key {path}: cannot read it ({reason})") from None
    try:
        return key_from_hex(text)
    except ValueError as exc:
        raise SigningKeyError(f"--signing-key {path}: {exc}") from None


@dataclass(frozen=True, slots=True)
class KeptKey:
    key: bytes | None
    timestamp: int


def parse_kept(data: bytes) -> KeptKey:
    try:
        document = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(document, dict) or document.get("format") != SIGNING_FORMAT:
        raise ValueError(f"format is not {SIGNING_FORMAT!r}")
    key_hex, timestamp = document.get("key"), document.get("timestamp")
    if isinstance(timestamp, bool) or not isinstance(timestamp, int) or timestamp < 0:
        raise ValueError("timestamp is not a count of 10 us")
    if key_hex is None:
        return KeptKey(None, timestamp)
    if not isinstance(key_hex, str):
        raise ValueError("key is not hex text")
    return KeptKey(key_from_hex(key_hex), timestamp)


def encode_kept(kept: KeptKey) -> bytes:
    document = {
        "format": SIGNING_FORMAT,
        "key": None if kept.key is None else kept.key.hex(),
        "timestamp": kept.timestamp,
    }
    return (json.dumps(document, indent=1) + "\n").encode("utf-8")


class SignedLink(Protocol):
    """What signing needs of a ground-station link (autopilot/links.py's MavLink)."""

    name: str

    def use_signing(self, signing: Signing | None, required: bool, link_id: int) -> None: ...

    def bad_counts(self) -> dict[str, int]: ...


class BoatSigning:
    """The SigningApi of the ground-station server, over the process's links."""

    def __init__(
        self,
        state: StateDir | None,
        *,
        command_line_key: bytes | None = None,
        required: Iterable[int] = (),
        trusted: Iterable[int] = (),
        unix_now: Callable[[], float],
    ) -> None:
        self._state = state
        self._unix_now = unix_now
        self.required = frozenset(required)
        self.trusted = frozenset(trusted)
        self._links: dict[int, SignedLink] = {}
        self._events: list[str] = []
        self._said: set[tuple[str, str]] = set()
        kept = self._load()
        self._kept_key = kept.key
        key = command_line_key if command_line_key is not None else kept.key
        self.source = "--signing-key" if command_line_key is not None else "the state folder"
        self.signing: Signing | None = None
        if key is not None:
            self.signing = Signing(key, kept.timestamp + RESTART_MARGIN_TICKS)
            self.signing.advance_to_unix(unix_now())
            if not self.signing.enabled:
                self.signing = None
        self._saved_timestamp = kept.timestamp
        self._next_save = unix_now() + SAVE_PERIOD_S

    def _load(self) -> KeptKey:
        if self._state is None:
            return KeptKey(None, 0)
        loaded = read_with_backup(self._state.file(SIGNING_FILE), parse_kept)
        if loaded.note is not None:
            self._events.append(loaded.note)
        return loaded.value if loaded.value is not None else KeptKey(None, 0)

    # --- the links --------------------------------------------------------------------------

    def attach(self, index: int, link: SignedLink) -> None:
        self._links[index] = link
        self._apply(index)

    def _apply(self, index: int) -> None:
        self._links[index].use_signing(self.signing, index in self.required, index)

    def requires_signing(self, link: int) -> bool:
        return self.signing is not None and link in self.required

    @property
    def configured(self) -> bool:
        """A key, or links that will want one: worth a line at start."""
        return self.signing is not None or bool(self.required) or bool(self.trusted)

    def describe(self) -> str:
        """One line for the start: what is signed and from where the key came."""
        if self.signing is None:
            if self.required:
                names = ", ".join(self._name(i) for i in sorted(self.required))
                return f"signing: no key yet; {names} will require it once SETUP_SIGNING sets one"
            return "signing: off (no key); every link takes unsigned packets"
        signed = [self._name(i) for i in sorted(self.required)] or ["no link ([links] signed)"]
        return f"signing: key from {self.source}; signed packets required on {', '.join(signed)}"

    def _name(self, index: int) -> str:
        link = self._links.get(index)
        return link.name if link is not None else f"gcs{index}"

    # --- SETUP_SIGNING ----------------------------------------------------------------------

    def setup(self, link: int, secret_key: bytes, initial_timestamp: int) -> str | None:
        if link not in self.trusted:
            return (
                f"SETUP_SIGNING refused: {self._name(link)} is not a trusted link "
                "([links] trusted)"
            )
        if len(secret_key) != KEY_LEN:
            return f"SETUP_SIGNING refused: a key is {KEY_LEN} bytes"
        if not any(secret_key) and initial_timestamp == 0:  # ArduPilot's "signing off"
            self.signing = None
            self._kept_key = None
            self._events.append(f"Signing removed (SETUP_SIGNING on {self._name(link)})")
        else:
            timestamp = max(initial_timestamp, self.signing.timestamp if self.signing else 0)
            candidate = Signing(secret_key, timestamp)
            candidate.advance_to_unix(self._unix_now())
            self.signing = candidate
            self._kept_key = candidate.secret_key
            self._events.append(f"Signing key set (SETUP_SIGNING on {self._name(link)})")
        for index in self._links:
            self._apply(index)
        self.save()
        return None

    # --- time, counters, storage ------------------------------------------------------------

    def tick(self) -> None:
        """Follow the host's clock, say new refusals, save the timestamp every 30 s."""
        now = self._unix_now()
        if self.signing is not None:
            self.signing.advance_to_unix(now)
        for link in self._links.values():
            counts = link.bad_counts()
            for kind in SIGNING_REFUSALS:
                if counts.get(kind) and (link.name, kind) not in self._said:
                    self._said.add((link.name, kind))
                    self._events.append(_refusal_line(link.name, kind))
        if now >= self._next_save:
            self._next_save = now + SAVE_PERIOD_S
            self.save()

    def save(self) -> None:
        """The key (the one SETUP_SIGNING set, never the command line's) and our timestamp."""
        if self._state is None:
            return
        timestamp = self.signing.timestamp if self.signing is not None else 0
        if self._kept_key is None and timestamp == 0 and self._saved_timestamp == 0:
            return  # nothing to keep, and nothing kept: leave no file behind
        self._saved_timestamp = timestamp
        self._state.save(SIGNING_FILE, encode_kept(KeptKey(self._kept_key, timestamp)), 0o600)

    def take_events(self) -> list[str]:
        events, self._events = self._events, []
        return events

    def close(self) -> None:
        if self.signing is not None:
            self.save()


def _refusal_line(link: str, kind: str) -> str:
    what = {
        "unsigned": "unsigned packets (signing is required there)",
        "signature": "packets with a bad signature (another key?)",
        "replayed": "replayed packets (old signing timestamps)",
        "signing_streams_full": "signed packets beyond its table of streams",
    }[kind]
    return f"{link}: dropping {what}; counted in the summary's bad_packets"
