"""The vehicle's side of the in-process harness: a `VehicleHost` fed as the process feeds it.

`python -m autopilot` (autopilot/app.py) and this class drive the same
`VehicleHost` through the same edges: the simulator's datagrams go into
`drivers.hil_link.HilSource.on_datagram`, which checks and decodes them, hands
the samples to the host as one batch and answers the frame through `HilSink`;
the ground station's bytes go through `autopilot.links.MavLink` (parsed per
datagram, answered in datagrams of at most 1400 bytes, logged both ways). Only
the transport differs: both edges sit on in-process loopback links instead of
UDP sockets, so the bytes, their float32 quantisation and the order of the work
are the process's:

- a frame: samples (`deliver`), the answer, then what the ground stations are due
  (`after_delivery`, the process's own method of the same name);
- a ground station's datagram, between frames: its replies, then a heartbeat at
  once when a request changed the mode or arming, else the vehicle's new lines.

What the process has and this does not: the silent-simulator watchdog (the world
here never falls silent: it is stepped by the same loop), signals, and the
free-running clock of hardware.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autopilot.app import COMPID_AUTOPILOT
from autopilot.clock import SteppedClock
from autopilot.config import AutopilotConfig
from autopilot.gcs.server import Message
from autopilot.host import VehicleHost
from autopilot.links import MavLink
from autopilot.params import Params
from autopilot.tlog import TlogWriter
from autopilot.vehicle import SEVERITY_WARNING
from drivers.hil_link import HilSink, HilSource
from drivers.links import Link
from drivers.mavlink import Encoder
from drivers.sources import SampleBatch

Say = Callable[[str], None]


class HostedVehicle:
    """The autopilot of one run, in this process, on two loopback links."""

    def __init__(
        self,
        config: AutopilotConfig,
        params: Params,
        sim_link: Link,
        gcs_link: Link,
        *,
        tlog_path: Path | None = None,
        on_line: Say | None = None,
    ) -> None:
        """`sim_link` and `gcs_link` are this side's ends; `tlog_path` keeps a tlog of
        every packet in and out, as the process does; `on_line` hears what the process
        would print on stderr (the vehicle's lines, the server's notes)."""
        self.clock = SteppedClock()
        self._on_line = on_line
        self.host = VehicleHost(
            config, params, clock=self.clock, tick_timer=time.perf_counter, on_say=self._said
        )
        sysid = int(params["SYSID_THISMAV"])
        self.tlog = TlogWriter(tlog_path, self.clock) if tlog_path is not None else None
        tap = self.tlog.write_all if self.tlog is not None else None
        self.sink = HilSink(sim_link, Encoder(sysid, COMPID_AUTOPILOT), lockstep=True, tap=tap)
        # HilSource reads its link itself only in `run`; the harness hands it each datagram.
        self.hil = HilSource(sim_link, self.sink, tap=tap)  # type: ignore[arg-type]
        self.host.runner.sinks.append(self.sink)
        log = self.tlog.write if self.tlog is not None else _discard
        self.gcs = MavLink("gcs0", gcs_link, Encoder(sysid, COMPID_AUTOPILOT), log)
        self.host.add_gcs_link(0)
        self._closed = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.sink.close()
        self.hil.close()
        self.gcs.close()
        self.host.close()
        if self.tlog is not None:
            self.tlog.close()

    # --- the simulator's frames (HilSource's sink) ----------------------------------------------

    def frame(self, datagram: bytes) -> None:
        """One datagram from the simulator: samples, the answer, the telemetry due."""
        self.hil.on_datagram(datagram, self)

    def now_usec(self) -> int:
        return self.host.now_usec()

    def deliver(self, batch: SampleBatch) -> None:
        self.host.deliver(batch)

    def after_delivery(self) -> None:
        if self.host.due():
            self._drain_events()
        self._send(self.host.outgoing())

    # --- the ground station ---------------------------------------------------------------------

    def has_gcs_input(self) -> bool:
        return self.gcs.link.pending()

    async def serve_gcs(self) -> None:
        """Every datagram the ground station has sent, handled as the process does."""
        host = self.host
        while self.gcs.link.pending():
            received = await self.gcs.receive()
            if received is None:
                return
            messages, _peer = received
            replies = host.receive(0, messages)
            if replies:
                self.gcs.send_all(replies)
            for note in host.gcs.take_notes():
                self._line(note)
            if host.changed_by_request():
                self._drain_events()
                self._send(host.outgoing(force=True))
            else:
                host.flush_messages()

    def _send(self, outgoing: dict[int, list[Message]]) -> None:
        messages = outgoing.get(0)
        if messages:
            self.gcs.send_all(messages)

    def _drain_events(self) -> None:
        for owner in (self.gcs, self.hil, self.sink):
            for line in owner.take_events():
                self.host.say(SEVERITY_WARNING, line)

    def _said(self, time_usec: int, _severity: int, text: str) -> None:
        self._line(f"[{time_usec / 1e6:9.3f} s] {text}")

    def _line(self, text: str) -> None:
        if self._on_line is not None:
            self._on_line(text)

    # --- the run's figures ----------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """The keys of the process's summary JSON that the scenario runner reads, and a few
        more for a look after the run."""
        stats = self.host.runner.stats
        return {
            "frames": self.hil.frames,
            "control_ticks": stats.ticks,
            "control_overruns": stats.overruns,
            "skipped_ticks": stats.skipped_ticks,
            "tick_compute_max_ms": round(stats.tick_compute_max_s * 1e3, 3),
            "runner_refusals": dict(stats.refused),
            "source_counters": {self.hil.name: dict(self.hil.counters)},
            "estimator_counters": dict(self.host.vehicle.estimator.counters),
            "gcs_refusals": self.host.gcs.refusals,
            "sim_time_s": self.clock.now_usec() / 1e6,
            "tlog": None if self.tlog is None else str(self.tlog.path),
        }


def _discard(_packet: bytes) -> None:
    """No tlog: the packets go nowhere."""
