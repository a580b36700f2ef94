"""What the ground-station layer needs from its host besides the vehicle: storage and signing.

The protocols stay pure; what touches the disk or the links' codecs lives in
the shell (autopilot/state.py, autopilot/signing.py) behind these two faces.
Both are optional: a server without them answers PREFLIGHT_STORAGE and
SETUP_SIGNING with the refusal a vehicle without storage or signing gives.
"""

from __future__ import annotations

from typing import Protocol

from autopilot.mission_items import MissionItem


class StorageApi(Protocol):
    def reset_params(self) -> str | None:
        """PREFLIGHT_STORAGE's reset to defaults: forget the stored parameters (the live
        values stay until a reboot, as ArduPilot's "reboot board"); a reason if refused."""
        ...

    def after_reboot(self) -> list[str]:
        """A soft reboot happened: the parameters become what a start would give now;
        the names whose value changed."""
        ...

    def mission_stored(self, items: list[MissionItem]) -> None:
        """A mission was accepted (or cleared: []); keep it for the next start."""
        ...


class SigningApi(Protocol):
    def setup(self, link: int, secret_key: bytes, initial_timestamp: int) -> str | None:
        """SETUP_SIGNING from `link`: install the key (all zeros and timestamp 0: remove
        it); the reason when refused (an untrusted link)."""
        ...

    def requires_signing(self, link: int) -> bool:
        """Whether `link` takes only signed packets now (a key exists and the config asks)."""
        ...
