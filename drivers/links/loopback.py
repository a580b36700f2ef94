"""An in-process pair of links with fault knobs, for tests (pycyphal ships one the same way).

`LoopbackLink.pair()` returns two connected ends. What one end sends the other
receives, unless a knob says otherwise: `drop` and `duplicate` are probabilities
per chunk, `delay_s` holds each chunk back on the event loop, and `fragment`
cuts every chunk at random places into several (a byte stream's behaviour), all
drawn from one seeded generator so a test sees the same faults every run.
`LoopbackHub` names pairs, so that code which opens links by URL can be handed
`loopback:NAME`.
"""

from __future__ import annotations

import asyncio
import itertools
import random
from dataclasses import dataclass

from drivers.links.base import Link
from drivers.links.url import ConnectionUrl, LinkError


@dataclass(frozen=True, slots=True)
class Faults:
    drop: float = 0.0
    duplicate: float = 0.0
    delay_s: float = 0.0
    fragment: bool = False

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a probability, got {value}")
        if not self.delay_s >= 0.0:
            raise ValueError(f"delay_s must be >= 0, got {self.delay_s}")


class LoopbackLink(Link):
    def __init__(
        self, url: ConnectionUrl, faults: Faults | None = None, seed: int = 0,
        queue_chunks: int = 1024,
    ) -> None:  # fmt: skip
        super().__init__(url, queue_chunks)
        self.faults = faults or Faults()
        self.stream = self.faults.fragment
        self._rng = random.Random(seed)
        self._other: LoopbackLink | None = None

    @classmethod
    def pair(
        cls, name: str = "pair", faults: Faults | None = None, seed: int = 0
    ) -> tuple[LoopbackLink, LoopbackLink]:
        """Two open, connected ends; `faults` apply to both directions."""
        a = cls(ConnectionUrl("loopback", host=f"{name}.a"), faults, seed)
        b = cls(ConnectionUrl("loopback", host=f"{name}.b"), faults, seed + 1)
        a._other, b._other = b, a
        a._up = b._up = True
        return a, b

    async def _open(self) -> None:
        raise LinkError(f"{self.url}: a loopback end is made by LoopbackLink.pair or a hub")

    def _send(self, data: bytes) -> bool:
        other = self._other
        if other is None or other.closed:
            return False
        faults, rng = self.faults, self._rng
        if faults.drop and rng.random() < faults.drop:
            return True  # handed over, then lost on the way, as on a real wire
        copies = 2 if faults.duplicate and rng.random() < faults.duplicate else 1
        chunks = self._fragments(data) if faults.fragment else [data]
        for _ in range(copies):
            for chunk in chunks:
                if faults.delay_s:
                    asyncio.get_running_loop().call_later(faults.delay_s, other._arrive, chunk)
                else:
                    other._arrive(chunk)
        return True

    def _arrive(self, chunk: bytes) -> None:
        if not self.closed:
            self._deliver(chunk)

    def _fragments(self, data: bytes) -> list[bytes]:
        cuts = sorted(self._rng.sample(range(1, len(data)), min(3, len(data) - 1)))
        bounds = [0, *cuts, len(data)]
        return [data[i:j] for i, j in itertools.pairwise(bounds)]

    def _close(self) -> None:
        other, self._other = self._other, None
        if other is not None:
            other._up = False


class LoopbackHub:
    """Named pairs: the first `open("loopback:NAME")` makes the pair, the second takes its end."""

    def __init__(self, faults: Faults | None = None, seed: int = 0) -> None:
        self.faults = faults
        self.seed = seed
        self._waiting: dict[str, LoopbackLink] = {}

    def open(self, url: ConnectionUrl) -> LoopbackLink:
        name = url.host
        if name in self._waiting:
            return self._waiting.pop(name)
        a, b = LoopbackLink.pair(name, self.faults, self.seed)
        self._waiting[name] = b
        return a
