"""The scenario runner with the vehicle and the simulated world in one process.

The two-process runner (`sitl.scenario.Runner`) launches `python -m sitl` and
`python -m autopilot`, talks to them over UDP and pauses the simulator with a
signal at the times its ground station acts. This runner is the same class with
the transport replaced: what the ground station does and when (mission upload,
arming, AUTO, guided steps, the faults such as `gcs_link_loss`), what it observes
and how the run is scored are inherited, not copied. The transport is:

- the simulator's side is `sitl.link.SimLink` itself, stepped one frame at a time
  (`step_frame`, `take_answer`, `pause_due`, `done`: the lockstep rules of the UDP
  link), its frames encoded by the same `FrameEncoder`;
- the vehicle's side is `HostedVehicle`: the `VehicleHost` behind the same HIL
  source and sink and the same MAVLink ground-station link as in the process;
- the ground station is the same `GroundStation`, on a loopback link that, like
  its `udpin` socket, sends nowhere until it has heard the vehicle.

The bytes between them are the bytes of the UDP run, so their float32 rounding is
too, and the order of the work is the lockstep order: a frame, its answer, the
telemetry it made due; the ground station's datagrams between frames; its actions
while the world holds still at the plan's pause times. The only freedom the
processes have that this runner fixes is when a ground-station heartbeat, sent on
the wall clock, reaches the vehicle: here always before the next frame, there
after one or two (see harness/README or the faithfulness test for what that
moves). No port, no signal, no log scraping, no child process: nothing two jobs on
one machine could share.
"""

from __future__ import annotations

import dataclasses
import io
import operator
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from autopilot.config import load_config
from autopilot.params import Params
from drivers.errors import JetpilotError
from drivers.links import LoopbackLink
from drivers.links.url import ConnectionUrl
from harness.hosted import HostedVehicle
from sitl.cli import Scenario
from sitl.config import BoatConfig, load_boat_config
from sitl.ground_station import GroundStation
from sitl.link import LinkOptions, SimLink
from sitl.scenario import DEFAULT_DURATION_S, RunFailed, Runner
from sitl.scenario_metrics import Truth
from sitl.scenario_plan import Plan
from sitl.world import World, truth_csv_header, truth_csv_row

DEADLINE_EVERY_FRAMES = 256  # how often the wall-clock timeout is looked at


class ListeningEnd(LoopbackLink):
    """A loopback end that sends nowhere until it has heard its peer, as a `udpin` socket
    (the ground station's) answers only the peer it last heard."""

    _heard = False

    def _send(self, data: bytes) -> bool:
        return self._heard and super()._send(data)

    def _deliver(self, data: bytes, peer: object = 0) -> None:
        self._heard = True
        super()._deliver(data, peer)


def loopback_pair(name: str, listening: bool = False) -> tuple[LoopbackLink, LoopbackLink]:
    """Two connected ends; with `listening` the second is a `ListeningEnd`."""
    a = LoopbackLink(ConnectionUrl("loopback", host=f"{name}.a"))
    b = (ListeningEnd if listening else LoopbackLink)(ConnectionUrl("loopback", host=f"{name}.b"))
    a._other, b._other = b, a
    a._up = b._up = True
    return a, b


class InProcessRunner(Runner):
    def __init__(
        self,
        path: Path,
        scenario: Scenario,
        plan: Plan,
        work_dir: Path | None = None,
        extra_params: Sequence[str] = (),
        *,
        boat: Path | None = None,
        wall_timeout_s: float | None = None,
    ) -> None:
        """`work_dir`: keep the truth CSV, the tlog and the vehicle's lines there (the
        two-process runner always writes them); None keeps nothing, the batch's way.
        `boat`: the simulated boat's config, over the scenario's `boat` (as `--boat`).
        `wall_timeout_s` fails a run that takes longer (a batch's job timeout)."""
        super().__init__(path, scenario, plan, work_dir or Path("."), extra_params, None, boat)
        self.keep_dir = work_dir
        self.boat_config: BoatConfig = load_boat_config(boat or scenario.boat)
        self.truth_states: list[Any] = []
        self._paused = False
        self._simlink: SimLink | None = None
        self._vehicle: HostedVehicle | None = None
        self._sim_end: LoopbackLink | None = None
        self._lines: TextIO = io.StringIO()
        self._wall_timeout_s = wall_timeout_s
        self._deadline = float("inf")

    # --- the run -------------------------------------------------------------------------------

    async def run(self) -> dict[str, Any]:
        launched = time.monotonic()
        if self._wall_timeout_s is not None:
            self._deadline = launched + self._wall_timeout_s
        summary: dict[str, Any] = {}
        try:
            self._build()
        except RunFailed as exc:
            self.failure = str(exc)
        else:
            assert self._vehicle is not None
            try:
                await self._fly()
            except RunFailed as exc:
                self.failure = str(exc)
            finally:
                await self._drain()  # as the two-process runner reads its socket out
                self._vehicle.close()
                summary = self._vehicle.summary()
        ended = time.monotonic()
        first_frame = self._first_frame_wall
        startup = None if first_frame is None else first_frame - launched
        truth = self.truth()
        truth_csv = self._keep(truth)
        return self._scored(truth, summary, ended - (first_frame or launched), startup, truth_csv)

    def _build(self) -> None:
        """The world, the vehicle and the ground station, joined by loopback links."""
        scenario, keep = self.scenario, self.keep_dir
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            self._lines = (keep / "autopilot.out").open("w", encoding="utf-8")
        try:
            config = load_config(None, overrides={"lockstep": True})
            overrides = dict(config.params)
            overrides["SYSID_THISMAV"] = float(config.links.sysid)
            for text in self.params:
                name, _, value = text.partition("=")
                overrides[name.strip().upper()] = float(value)
            params = Params(overrides=overrides)
        except (JetpilotError, ValueError) as exc:
            raise RunFailed(f"autopilot: {exc}") from None
        world = World(
            self.boat_config,
            scenario.home,
            scenario.seed if scenario.seed is not None else 0,
            environment=scenario.environment,
            faults=scenario.faults,
            battery=scenario.battery_of(self.boat_config.battery),
        )
        options = LinkOptions(
            frame_usec=self.boat_config.frame_period_usec,
            lockstep=True,
            duration_s=scenario.duration_s or DEFAULT_DURATION_S,
            pause_at_s=self.pause_times_s,
        )
        vehicle_sim, self._sim_end = loopback_pair("sim")
        vehicle_gcs, station = loopback_pair("gcs", listening=True)
        self._simlink = SimLink(
            world,
            self._sim_end,  # type: ignore[arg-type]  # stepped here, never read by its loops
            options,
            on_step=self.truth_states.append,
            log=self._lines,
        )
        tlog = None if keep is None else keep / "logs" / "jetpilot-inprocess.tlog"
        if tlog is not None and tlog.exists():
            tlog.unlink()  # a kept folder run again: the log is this run's
        self._vehicle = HostedVehicle(
            config, params, vehicle_sim, vehicle_gcs, tlog_path=tlog, on_line=self._line
        )
        self._gs = GroundStation(station)

    def _line(self, text: str) -> None:
        self._lines.write(text + "\n")

    # --- the transport: what the two-process runner does with sockets and signals --------------

    async def _pump(self, timeout_s: float) -> None:
        """One step of the conversation: the vehicle takes what the ground station sent;
        then the ground station one datagram of the vehicle's, or else the world one frame
        (unless it holds still or is done). `timeout_s` is the two-process runner's wall-
        clock wait; nothing here waits."""
        gs, vehicle, sim = self._gs, self._vehicle, self._simlink
        assert gs is not None and vehicle is not None and sim is not None
        if vehicle.has_gcs_input():
            await vehicle.serve_gcs()
        if gs.endpoint.pending():
            self._heard(gs.take())
            self._heartbeat_if_due()
            return
        self._heartbeat_if_due()
        if vehicle.has_gcs_input():
            return
        if self._paused or sim.done():
            if self._paused:
                raise RunFailed(
                    f"the vehicle fell silent while the world held still at "
                    f"{sim.world.time_usec / 1e6:.3f} s"
                )
            return
        if sim.pause_due():
            self._paused = True
            self._pauses_seen += 1
            return
        self._frame()

    def _frame(self) -> None:
        """One frame of the world to the vehicle, and its answer back, in lockstep."""
        sim, vehicle, sim_end = self._simlink, self._vehicle, self._sim_end
        assert sim is not None and vehicle is not None and sim_end is not None
        if sim.stats.frames % DEADLINE_EVERY_FRAMES == 0 and time.monotonic() > self._deadline:
            raise RunFailed(f"timeout: still running after {self._wall_timeout_s:g} s")
        datagram, expected = sim.step_frame()
        vehicle.frame(datagram)
        answered = False
        while (answer := sim_end.recv_nowait()) is not None:
            answered |= sim.take_answer(answer, expected)
        if not answered:
            raise RunFailed(f"the vehicle did not answer the frame at {expected} us")

    def _resume(self) -> None:
        self._resumes += 1
        self._paused = False

    async def _until(
        self, condition: Any, timeout_reason: str | None, pausing: bool = False
    ) -> None:
        """Converse until `condition()`; the world reaching its duration ends the wait (and
        fails the run when a `timeout_reason` says it was waiting for something)."""
        gs, sim = self._gs, self._simlink
        assert gs is not None and sim is not None
        while not condition():
            if sim.done() and not self._busy():
                if timeout_reason is not None:
                    raise RunFailed(f"{timeout_reason}: the run ended at {sim.world.time_usec} us")
                return
            await self._pump(0.0)

    def _busy(self) -> bool:
        gs, vehicle = self._gs, self._vehicle
        assert gs is not None and vehicle is not None
        return gs.endpoint.pending() or vehicle.has_gcs_input()

    # --- the truth -----------------------------------------------------------------------------

    def truth(self) -> Truth | None:
        """The simulator's truth at every physics step, as the two-process runner reads it
        back from the CSV (whose floats are written exactly: the arrays are equal)."""
        states = self.truth_states
        if not states:
            return None
        names = [f.name for f in dataclasses.fields(Truth)]
        # One row of the truth's fields per state, then a column per field (contiguous).
        columns = np.array(list(map(operator.attrgetter(*names), states)), dtype=float).T.copy()
        return Truth(**dict(zip(names, columns, strict=True)))

    def _keep(self, truth: Truth | None) -> str | None:
        """The truth CSV in the kept folder, as `python -m sitl --truth` writes it."""
        if not self._lines.closed and self.keep_dir is not None:
            self._lines.close()
        if self.keep_dir is None or truth is None:
            return None
        path = self.keep_dir / "truth.csv"
        with path.open("w", encoding="utf-8") as f:
            f.write(truth_csv_header() + "\n")
            f.write("".join([truth_csv_row(s) + "\n" for s in self.truth_states]))
        return str(path)
