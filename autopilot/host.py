"""The vehicle and what every host does around it, without the I/O: one class for all.

`VehicleHost` owns the vehicle, its control runner and its ground-station server,
and carries what happens between them: a tick's events to the ground stations, a
ground station's requests to the vehicle, the vehicle's messages to STATUSTEXT,
and the telemetry when it is due. It reads no clock and touches no socket. Three
hosts drive it the same way, so none keeps a copy of this logic:

- the live process (autopilot/app.py) feeds it samples from its sources and
  messages from its links, and sends what it returns;
- replay's re-run feeds it the samples and the ground station's messages of a log,
  in the order they were handled;
- the in-process harness feeds it the simulated world's frames and the scenario's
  ground-station actions.

The order of work is the live process's: a batch of samples (`deliver`), then the
answer to the source (the host's own business), then `outgoing()`; a ground
station's messages (`receive`) between batches.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from autopilot.clock import SteppedClock
from autopilot.config import AutopilotConfig
from autopilot.gcs.host_api import SigningApi, StorageApi
from autopilot.gcs.server import GcsServer, Message
from autopilot.guidance.events import WaypointReached
from autopilot.params import Params
from autopilot.runner import ControlRunner, Tick
from autopilot.vehicle import Vehicle
from drivers.sources import SampleBatch

# A simulator frame is 30 ms: the ground stations are served after every frame, so no
# stream can go faster than that (on hardware, after every control tick).
SIM_FRAME_S = 0.03

Say = Callable[[int, int, str], None]  # (vehicle time in µs, severity, text)


class VehicleHost:
    def __init__(
        self,
        config: AutopilotConfig,
        params: Params,
        *,
        clock: SteppedClock | None = None,
        tick_timer: Callable[[], float] | None = None,
        on_say: Say | None = None,
        storage: StorageApi | None = None,
        signing: SigningApi | None = None,
    ) -> None:
        """`tick_timer` (the host's performance counter) measures overruns; `on_say` hears
        every line the vehicle says, before it goes out as a STATUSTEXT; `storage` and
        `signing` are the ground-station server's (the state folder, the links' signing)."""
        self.config = config
        self.params = params
        self.clock = clock if clock is not None else SteppedClock()
        self.vehicle = Vehicle(params, config.estimator)
        self.runner = ControlRunner(
            self.vehicle,
            params,
            lockstep=config.links.lockstep,
            routes=dict(config.routes),
            tick_timer=tick_timer,
            clock=self.clock,
        )
        self.runner.on_tick.append(self._on_tick)
        simulated = any(spec.kind == "hil" for spec in config.sensors)
        period = SIM_FRAME_S if simulated else params["CTRL_TS"]
        self.gcs = GcsServer(
            self.vehicle,
            params,
            sysid=int(params["SYSID_THISMAV"]),
            telemetry_period_s=period,
            storage=storage,
            signing=signing,
        )
        self.on_say = on_say
        self._state_changed = True  # the vehicle changed since the last ground-station tick

    def close(self) -> None:
        self.runner.close()

    # --- samples ------------------------------------------------------------------------------

    def now_usec(self) -> int:
        return self.runner.now_usec()

    def now_s(self) -> float:
        return self.clock.now_usec() / 1e6

    def deliver(self, batch: SampleBatch) -> None:
        self.runner.deliver(batch)

    def _on_tick(self, tick: Tick) -> None:
        self._state_changed |= tick.changed or bool(tick.events)
        for event in tick.events:
            if isinstance(event, WaypointReached):
                self.gcs.mission_item_reached(event.seq)

    # --- ground stations ------------------------------------------------------------------------

    def add_gcs_link(self, index: int) -> None:
        self.gcs.add_link(index, self.now_s())

    def receive(self, index: int, messages: Sequence[object]) -> list[Message]:
        """A ground station's messages from link `index`: the replies for that link."""
        now = self.now_s()
        replies: list[Message] = []
        for msg in messages:
            replies += self.gcs.on_message(index, msg, now)
        return replies

    def changed_by_request(self) -> bool:
        """Whether a request changed the mode or arming: a heartbeat is due at once."""
        return self.vehicle.take_changed()

    def outgoing(self, *, force: bool = False) -> dict[int, list[Message]]:
        """What is due to each link now: telemetry, retries, broadcasts, the vehicle's lines.

        Empty until something is due, unless the vehicle changed (a heartbeat then goes at
        once) or `force`: building a snapshot for nothing is the dearest part of a tick.
        """
        self.flush_messages()
        if not (force or self.due()):
            return {}
        self._state_changed = False
        return self.gcs.tick(self.now_s())

    def due(self) -> bool:
        """Whether `outgoing()` would send something now."""
        return self._state_changed or self.now_s() >= self.gcs.quiet_until()

    def say(self, severity: int, text: str) -> None:
        """A line for every ground station (and `on_say`), on vehicle time."""
        if self.on_say is not None:
            self.on_say(self.clock.now_usec(), severity, text)
        self.gcs.say(severity, text)

    def flush_messages(self) -> None:
        """The vehicle's own lines (refusals, failsafes, waypoints) out as STATUSTEXT."""
        for message in self.vehicle.drain_messages():
            self.say(message.severity, message.text)
