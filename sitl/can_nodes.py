"""The simulated boat's ESC and servos as DroneCAN nodes (`python -m sitl --actuators dronecan`).

Two nodes, each with its own node id, NodeStatus and GetNodeInfo, sharing one
python-can bus (one socket and one reader thread, `BusHub`):
- the ESC node takes `uavcan.equipment.esc.RawCommand` (the two jets' slots;
  both jets share one motor in the model, so it drives it with the mean of the
  two, and says once if they differ) and publishes `uavcan.equipment.esc.Status`
  for each slot with the simulated RPM, the pack's voltage and the current the
  ESC draws from it (sitl/battery.py), at the RPM sensor's rate. Like a real ESC
  it stops its motor when it has heard no RawCommand for `ESC_TIMEOUT_S` (0.5 s)
  of the simulated clock.
- the servo node takes `uavcan.equipment.actuator.ArrayCommand` entries for the
  nozzle's and the bucket's actuator ids and reads them back into the command's
  meaning with the same mapping the autopilot uses (`DroneCanSettings`).

Time. The nodes live in the simulated world: "heard", "timeout" and the status
rate are simulated time, so a run is a function of its inputs. In lockstep the
frame's answer (HIL_ACTUATOR_CONTROLS) still paces the world; the values come
from the bus, tied to the answer by the sync mark (`drivers.can.sync`): the link
asks `lockstep_command(T)`, which waits (bounded) until both nodes have heard
mark T and returns what they had heard just before it. In real time the link
asks `realtime_command(t)`: the newest values heard.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
import time
from collections import OrderedDict
from typing import Any, TextIO

import dronecan

from drivers.can.bus import BusHub, CanBus
from drivers.can.node import MODE_OPERATIONAL, CanNode, NodeIdentity
from drivers.can.settings import RAW_MAX
from drivers.can.sync import FlexDebug, read_sync_mark
from drivers.samples import ActuatorCommand
from sitl.can_options import SimCanOptions

RawCommand = dronecan.uavcan.equipment.esc.RawCommand
ArrayCommand = dronecan.uavcan.equipment.actuator.ArrayCommand
EscStatus = dronecan.uavcan.equipment.esc.Status
ESC_TIMEOUT_S = 0.5
MARKS_KEPT = 64


class _Marked:
    """The newest value heard, and the value as it was at each sync mark."""

    def __init__(self, initial: Any) -> None:
        self.on_mark: Any = None  # called after each mark (the waiting link is woken)
        self.latest = initial
        self.heard_since_mark = False
        self.marks: OrderedDict[int, tuple[Any, bool]] = OrderedDict()
        self.newest_mark = -1

    def hear(self, value: Any) -> None:
        self.latest = value
        self.heard_since_mark = True

    def mark(self, time_usec: int) -> None:
        self.marks[time_usec] = (self.latest, self.heard_since_mark)
        self.heard_since_mark = False
        self.newest_mark = max(self.newest_mark, time_usec)
        while len(self.marks) > MARKS_KEPT:
            self.marks.popitem(last=False)
        if self.on_mark is not None:
            self.on_mark()


class SimEscNode:
    """The ESC: RawCommand in, esc.Status out, motor stopped after ESC_TIMEOUT_S of silence."""

    def __init__(self, node: CanNode, options: SimCanOptions, log: TextIO) -> None:
        self.node = node
        self.slots = options.settings.esc_indices
        self.log = log
        self.throttle = _Marked(0.0)
        self.heard_usec: int | None = None  # simulated time the last RawCommand was heard
        self.powered_usec: int | None = None  # simulated time of the first frame
        self.stopped = False  # stopped by the timeout, until a RawCommand comes
        self.commands = 0
        self._said: set[str] = set()
        node.subscribe(RawCommand, self._on_raw)
        node.subscribe(FlexDebug, self._on_flex)

    def _on_raw(self, message: Any, source: int, _arrival: float) -> None:
        cmd = list(message.cmd)
        if len(cmd) <= max(self.slots):
            self._say("short", f"sitl: RawCommand from node {source} has {len(cmd)} slots, "
                               f"the jets are in {list(self.slots)}; ignored")  # fmt: skip
            return
        values = [min(max(cmd[slot], 0), RAW_MAX) / RAW_MAX for slot in self.slots]
        if values[0] != values[1]:
            self._say("differ", f"sitl: RawCommand slots {list(self.slots)} differ ({cmd}); "
                                "the shared motor takes their mean")  # fmt: skip
        self.throttle.hear(sum(values) / len(values))
        self.commands += 1

    def _on_flex(self, message: Any, _source: int, _arrival: float) -> None:
        mark = read_sync_mark(message)
        if mark is not None:
            self.throttle.mark(mark)

    def throttle_at(self, time_usec: int, value: float, heard: bool) -> float:
        """The motor command at simulated `time_usec`, given what was heard up to then."""
        if heard:
            self.heard_usec = time_usec
            if self.stopped:
                self.stopped = False
                print(f"sitl: ESC node {self.node.node_id}: RawCommand again at "
                      f"{time_usec / 1e6:.3f} s", file=self.log, flush=True)  # fmt: skip
        if self.heard_usec is None:
            # Never commanded yet: still, and the timeout counts from power-up, so a first
            # RawCommand heard a frame after the first mark is not a stop.
            if self.powered_usec is None:
                self.powered_usec = time_usec
            if time_usec - self.powered_usec <= ESC_TIMEOUT_S * 1e6:
                return 0.0
        if self.heard_usec is None or time_usec - self.heard_usec > ESC_TIMEOUT_S * 1e6:
            if not self.stopped:
                self.stopped = True
                print(f"sitl: ESC node {self.node.node_id}: no RawCommand for "
                      f"{ESC_TIMEOUT_S:g} s at {time_usec / 1e6:.3f} s; motor stopped",
                      file=self.log, flush=True)  # fmt: skip
            return 0.0
        return value

    def publish(self, rpm: float, voltage_v: float, current_a: float) -> None:
        """One esc.Status for each jet's slot: the pack's voltage, each ESC's input current."""
        for slot in self.slots:
            self.node.broadcast(EscStatus(
                error_count=0, voltage=voltage_v, current=current_a,
                temperature=math.nan, rpm=max(-131072, min(131071, round(rpm))),
                power_rating_pct=0, esc_index=slot,
            ))  # fmt: skip

    def _say(self, kind: str, line: str) -> None:
        if kind not in self._said:
            self._said.add(kind)
            print(line, file=self.log, flush=True)


class SimServoNode:
    """The nozzle and bucket servos: ArrayCommand in, the command's meaning out."""

    def __init__(self, node: CanNode, options: SimCanOptions) -> None:
        self.node = node
        self.settings = options.settings
        self.servos = _Marked((0.0, 0.0))  # (nozzle, bucket) as the command means them
        self.commands = 0
        node.subscribe(ArrayCommand, self._on_array)
        node.subscribe(FlexDebug, self._on_flex)

    def _on_array(self, message: Any, _source: int, _arrival: float) -> None:
        s = self.settings
        nozzle, bucket = self.servos.latest
        for item in message.commands:
            value = float(item.command_value)
            if item.command_type != s.command_type or not math.isfinite(value):
                continue
            if item.actuator_id == s.nozzle_actuator_id:
                nozzle = s.nozzle_from_value(value)
            elif item.actuator_id == s.bucket_actuator_id:
                bucket = s.bucket_from_value(value)
        self.servos.hear((nozzle, bucket))
        self.commands += 1

    def _on_flex(self, message: Any, _source: int, _arrival: float) -> None:
        mark = read_sync_mark(message)
        if mark is not None:
            self.servos.mark(mark)


class SimCanActuators:
    """Both nodes, as the link asks for commands and reports the motor (see the module doc)."""

    def __init__(self, esc: SimEscNode, servo: SimServoNode, options: SimCanOptions,
                 log: TextIO) -> None:  # fmt: skip
        self.esc = esc
        self.servo = servo
        self.options = options
        self.log = log
        self.sync_waits = 0
        self.sync_late = 0  # answers whose mark did not come in time
        self._tasks: list[asyncio.Task[None]] = []
        self._marked = asyncio.Event()
        esc.throttle.on_mark = servo.servos.on_mark = self._marked.set

    @classmethod
    def open(cls, options: SimCanOptions, log: TextIO | None = None) -> SimCanActuators:
        """Open both nodes' buses now (CanError, one line, when the bus cannot be opened)."""
        log = log if log is not None else sys.stderr
        hub = BusHub(CanBus.open(options.bus))
        esc_bus, servo_bus = hub.view(), hub.view()
        esc_node = CanNode(esc_bus, NodeIdentity(options.esc_node_id, "org.jetpilot.sim.esc"))
        servo_id = NodeIdentity(options.servo_node_id, "org.jetpilot.sim.servo")
        servo_node = CanNode(servo_bus, servo_id)
        for node in (esc_node, servo_node):
            node.mode = MODE_OPERATIONAL
        return cls(SimEscNode(esc_node, options, log), SimServoNode(servo_node, options),
                   options, log)  # fmt: skip

    @property
    def nodes(self) -> tuple[CanNode, CanNode]:
        return self.esc.node, self.servo.node

    async def start(self) -> None:
        """NodeStatus of both nodes, and frames handled as they come, on this loop."""
        for node in self.nodes:
            self._tasks.append(asyncio.ensure_future(node.run()))
        await asyncio.sleep(0)

    def _pump(self) -> None:
        for node in self.nodes:
            node.process_pending()
            for line in node.take_events():
                print(f"sitl: {line}", file=self.log, flush=True)

    async def lockstep_command(self, time_usec: int) -> ActuatorCommand:
        """The command the bus carried for the answer of time `time_usec` (module doc)."""
        esc, servo = self.esc.throttle, self.servo.servos
        self._pump()
        if esc.newest_mark < time_usec or servo.newest_mark < time_usec:
            self.sync_waits += 1
            deadline = time.monotonic() + self.options.sync_timeout_s
            while esc.newest_mark < time_usec or servo.newest_mark < time_usec:
                if time.monotonic() >= deadline:
                    self.sync_late += 1
                    if self.sync_late == 1:
                        print(f"sitl: no sync mark for {time_usec / 1e6:.3f} s on the bus "
                              f"within {self.options.sync_timeout_s:g} s; stepping with the "
                              "newest commands heard (this run is no longer reproducible)",
                              file=self.log, flush=True)  # fmt: skip
                    return self._command(time_usec, esc.latest, esc.heard_since_mark,
                                         servo.latest)  # fmt: skip
                self._marked.clear()
                self._pump()
                if esc.newest_mark >= time_usec and servo.newest_mark >= time_usec:
                    break
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._marked.wait(), deadline - time.monotonic())
        throttle, heard = esc.marks.get(time_usec, (esc.latest, esc.heard_since_mark))
        servos, _ = servo.marks.get(time_usec, (servo.latest, False))
        return self._command(time_usec, throttle, heard, servos)

    def realtime_command(self, time_usec: int) -> ActuatorCommand:
        """The newest values heard, at simulated `time_usec`."""
        self._pump()
        esc = self.esc.throttle
        heard, esc.heard_since_mark = esc.heard_since_mark, False
        return self._command(time_usec, esc.latest, heard, self.servo.servos.latest)

    def _command(self, time_usec: int, throttle: float, heard: bool,
                 servos: tuple[float, float]) -> ActuatorCommand:  # fmt: skip
        motor = self.esc.throttle_at(time_usec, throttle, heard)
        return ActuatorCommand(time_usec, motor, servos[0], servos[1])

    def after_frame(self, frame: Any, voltage_v: float, esc_current_a: float) -> None:
        """esc.Status for each RPM reading the frame made (the RPM sensor's rate)."""
        for sample in frame.rpm:
            self.esc.publish(sample.rpm, voltage_v, esc_current_a)

    def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for node in self.nodes:
            node.close()
