"""`GcsServer`: the vehicle's side of MAVLink for any number of ground-station links.

Pure: it takes parsed pymavlink messages and the time (`now`, monotonic
seconds) and returns pymavlink messages; the caller packs them with the codec
(sysid SYSID_THISMAV, compid 1) and sends them. Replies go to the link a request
came in on; telemetry, heartbeats, STATUSTEXT from `say`, parameter changes and
MISSION_ITEM_REACHED go to every link. Incoming messages need their header
(`get_srcSystem()`), which every parsed message has.

Every message passes the same gate before a handler sees it:
1. it must be for us (target system and component 0 or ours);
2. a write (a command, a mode change, a parameter or mission write, a guided
   target, a stream rate) from a system other than SYSID_MYGCS is refused when
   SYSID_ENFORCE is 1; MANUAL_CONTROL is taken from SYSID_MYGCS only, always
   (as ArduPilot Rover does);
3. its checker (`inbound.CHECKERS`) turns it into a checked value or a refusal.
A refusal gets the answer its message expects (COMMAND_ACK DENIED, MISSION_ACK
with the MAV_MISSION error of the field, the PARAM_VALUE still stored), is
counted in `refusals` by message and reason, and is explained by a STATUSTEXT
and a log line (`take_notes`) the first time that reason is seen.

Only SYSID_MYGCS's heartbeats (and its MANUAL_CONTROL and RC_CHANNELS_OVERRIDE)
keep the ground-station failsafe quiet, as in ArduPilot; the server tells the
vehicle (`VehicleApi.note_gcs_heartbeat`). On a link that requires signing an
unsigned heartbeat (which the codec lets through, so a station that cannot sign
is still seen) does not count.

Storage and signing are the host's (`host_api.py`): PREFLIGHT_STORAGE's reset,
the parameters after a reboot, every accepted mission, and SETUP_SIGNING go
there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs import ftp
from autopilot.gcs.commands import CommandHandler, set_mode_command
from autopilot.gcs.fields import Refusal
from autopilot.gcs.host_api import SigningApi, StorageApi
from autopilot.gcs.identity import heartbeat
from autopilot.gcs.inbound import (
    CHECKERS,
    DataStreamRequest,
    FtpRequest,
    Heartbeat,
    ManualControl,
    ParamRequestRead,
    ParamSet,
    PositionTarget,
    RcOverride,
    SetupSigning,
    Timesync,
    check,
)
from autopilot.gcs.inbound_commands import READ_ONLY_COMMANDS, Command, SetMode
from autopilot.gcs.inbound_mission import (
    GuidedTarget,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionItemIn,
    MissionRequest,
    MissionRequestList,
    MissionSetCurrent,
)
from autopilot.gcs.mission_protocol import MissionProtocol
from autopilot.gcs.params_protocol import ParamsProtocol
from autopilot.gcs.telemetry import Telemetry
from autopilot.gcs.vehicle_api import VehicleApi, VehicleSnapshot
from autopilot.gcs.wire import COMPID, Reply, addressed_to_us, char_field, sender, statustext
from autopilot.mission_items import MissionItem
from autopilot.mode_numbers import AUTO
from autopilot.params import Params

Message: TypeAlias = mav.MAVLink_message
# Incoming messages are dispatched by id, so each route knows the concrete class.
Incoming: TypeAlias = Any
# The period at which the shell ticks the server (one HIL frame): the fastest telemetry.
TELEMETRY_PERIOD_S = 0.03
SAY_SEVERITY = mav.MAV_SEVERITY_WARNING


@dataclass(frozen=True, slots=True)
class Route:
    """How one message id is handled once checked.

    `writes(msg)`: whether SYSID_ENFORCE guards it; `mygcs_only`: taken from
    SYSID_MYGCS only, enforced or not; `nak(link, msg, refusal)`: the answer to a
    refusal, for the link it came in on.
    """

    handle: Callable[[int, Any, float], Reply]
    writes: Callable[[Incoming], bool]
    nak: Callable[[int, Incoming, Refusal], list[Message]]
    mygcs_only: bool = False


def _always(_msg: Incoming) -> bool:
    return True


def _never(_msg: Incoming) -> bool:
    return False


def _no_answer(_link: int, _msg: Incoming, _refusal: Refusal) -> list[Message]:
    return []


class GcsServer:
    def __init__(
        self,
        vehicle: VehicleApi,
        params: Params,
        *,
        sysid: int | None = None,
        mission_timeout_s: float = 1.0,
        mission_retries: int = 5,
        telemetry_period_s: float = TELEMETRY_PERIOD_S,
        storage: StorageApi | None = None,
        signing: SigningApi | None = None,
    ) -> None:
        self.sysid = int(params["SYSID_THISMAV"]) if sysid is None else sysid
        self._vehicle = vehicle
        self._params_table = params
        self._storage = storage
        self._signing = signing
        self._telemetry = Telemetry(fastest_s=telemetry_period_s)
        self._params = ParamsProtocol(params)
        self._mission = MissionProtocol(self._mission_accepted, mission_timeout_s, mission_retries)
        self._commands = CommandHandler(vehicle, self._telemetry, self.sysid, storage)
        self._peers: dict[int, set[tuple[int, int]]] = {}
        self._gcs_heartbeat: dict[int, float] = {}
        self._broadcast: list[Message] = []
        self._changed_params: list[tuple[str, int | None]] = []
        self._handling_link: int | None = None
        self._chunk_id = 0
        self._state: tuple[int, bool, int] | None = None
        self._mission_seq: int | None = None
        self._refusals: dict[str, dict[str, int]] = {}
        self._said: set[str] = set()
        self._notes: list[str] = []
        self.ignored: dict[str, int] = {}  # parsed messages no route takes, by name
        params.observe(self._on_param_change)
        self._routes = self._build_routes()
        unchecked = sorted(set(self._routes) - set(CHECKERS))
        if unchecked:
            raise RuntimeError(f"message ids {unchecked} have a handler but no checker")

    def _build_routes(self) -> dict[int, Route]:
        mission_nak = self._mission_nak
        command_nak = self._command_nak
        return {
            mav.MAVLINK_MSG_ID_HEARTBEAT: Route(self._heartbeat, _never, _no_answer),
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: Route(self._param_list, _never, _no_answer),
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ: Route(self._param_read, _never, _no_answer),
            mav.MAVLINK_MSG_ID_PARAM_SET: Route(self._param_set, _always, self._param_nak),
            mav.MAVLINK_MSG_ID_MISSION_COUNT: Route(self._mission_count, _always, mission_nak),
            mav.MAVLINK_MSG_ID_MISSION_ITEM_INT: Route(self._mission_item, _always, mission_nak),
            mav.MAVLINK_MSG_ID_MISSION_ITEM: Route(self._mission_item, _always, mission_nak),
            mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: Route(self._request_list, _never, mission_nak),
            mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT: Route(self._request_item, _never, mission_nak),
            mav.MAVLINK_MSG_ID_MISSION_REQUEST: Route(self._request_item, _never, mission_nak),
            mav.MAVLINK_MSG_ID_MISSION_ACK: Route(self._mission_ack, _never, _no_answer),
            mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: Route(self._clear_all, _always, mission_nak),
            mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT: Route(
                self._mission_set_current, _always, self._set_current_nak
            ),
            mav.MAVLINK_MSG_ID_COMMAND_LONG: Route(self._command, _writes_command, command_nak),
            mav.MAVLINK_MSG_ID_COMMAND_INT: Route(self._command, _writes_command, command_nak),
            mav.MAVLINK_MSG_ID_SET_MODE: Route(self._set_mode, _always, self._set_mode_nak),
            mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: Route(
                self._position_target, _always, _no_answer
            ),
            mav.MAVLINK_MSG_ID_MANUAL_CONTROL: Route(
                self._manual_control, _always, _no_answer, mygcs_only=True
            ),
            mav.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: Route(
                self._rc_override, _always, _no_answer, mygcs_only=True
            ),
            mav.MAVLINK_MSG_ID_SETUP_SIGNING: Route(self._setup_signing, _always, _no_answer),
            mav.MAVLINK_MSG_ID_TIMESYNC: Route(self._timesync, _never, _no_answer),
            mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: Route(
                self._request_data_stream, _always, _no_answer
            ),
            mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: Route(self._ftp, _never, _no_answer),
        }

    # Links and peers.

    def add_link(self, link: int, now: float) -> None:
        """Start telemetry on a link (an outbound link streams before anyone speaks)."""
        self._telemetry.add_link(link, now)
        self._peers.setdefault(link, set())

    @property
    def links(self) -> list[int]:
        return self._telemetry.links

    @property
    def handled_ids(self) -> list[int]:
        """Every message id a handler takes (each has a checker)."""
        return sorted(self._routes)

    def seconds_since_gcs_heartbeat(self, now: float) -> float | None:
        """Since the newest SYSID_MYGCS HEARTBEAT on any link; None if none was ever heard."""
        if not self._gcs_heartbeat:
            return None
        return now - max(self._gcs_heartbeat.values())

    def last_gcs_heartbeat(self, link: int) -> float | None:
        return self._gcs_heartbeat.get(link)

    @property
    def mission(self) -> list[MissionItem]:
        return self._mission.items

    def restore_mission(self, items: list[MissionItem]) -> None:
        """The mission kept from the last run, as if just uploaded (not stored again)."""
        self._mission.restore(items)
        self._vehicle.set_mission(list(items))

    def _mission_accepted(self, items: list[MissionItem]) -> None:
        self._vehicle.set_mission(items)
        if self._storage is not None:
            self._storage.mission_stored(list(items))

    @property
    def refusals(self) -> dict[str, dict[str, int]]:
        """Messages refused at the edge: by message name, then by reason ("param1:inf")."""
        return {name: dict(reasons) for name, reasons in self._refusals.items()}

    def take_notes(self) -> list[str]:
        """The lines for the log since the last call: each kind of refusal, the first time."""
        notes, self._notes = self._notes, []
        return notes

    # Input.

    def on_message(self, link: int, msg: Incoming, now: float) -> list[Message]:
        """Handle one message from `link`; return the replies for that same link."""
        self.add_link(link, now)
        src = sender(msg)
        if src == (self.sysid, COMPID):
            return []  # our own packet echoed back, e.g. by a broadcast UDP link
        out: list[Message] = []
        peers = self._peers[link]
        if src not in peers:
            peers.add(src)
            snapshot = self._vehicle.snapshot()
            out.append(heartbeat(snapshot.custom_mode, snapshot.armed, snapshot.system_status))
        msg_id = msg.get_msgId()
        route = self._routes.get(msg_id)
        if route is None:
            name = msg.get_type()
            self.ignored[name] = self.ignored.get(name, 0) + 1
            return out
        if not addressed_to_us(msg, self.sysid):
            return out
        value = self._refusal_for_sender(route, msg, src) or check(msg, self._params_table)
        if isinstance(value, Refusal):
            out.extend(route.nak(link, msg, value))
            out.extend(self._refused(value))
            return out
        self._handling_link = link
        try:
            reply = route.handle(link, value, now)
        finally:
            self._handling_link = None
        out.extend(reply.messages)
        out.extend(self._reason(reply))
        if route.writes(msg):
            # A read changes nothing to announce, and a snapshot is the dearest part.
            self._note_state(self._vehicle.snapshot(), now)
        return out

    def _refusal_for_sender(
        self, route: Route, msg: Incoming, src: tuple[int, int]
    ) -> Refusal | None:
        mygcs = int(self._params_table["SYSID_MYGCS"])
        if src[0] == mygcs:
            return None
        name = msg.get_type()
        if route.mygcs_only:
            text = f"{name} from system {src[0]} refused: taken from SYSID_MYGCS ({mygcs}) only"
            return Refusal(name, "sysid", text, mav.MAV_MISSION_DENIED)
        if self._params_table["SYSID_ENFORCE"] and route.writes(msg):
            text = (
                f"{name} from system {src[0]} refused: SYSID_ENFORCE accepts "
                f"SYSID_MYGCS ({mygcs}) only"
            )
            return Refusal(name, "sysid", text, mav.MAV_MISSION_DENIED)
        return None

    # Output.

    def say(self, severity: int, text: str) -> None:
        """A STATUSTEXT for every link, chunked when longer than 50 characters."""
        self._broadcast.extend(self._text(severity, text))

    def mission_item_reached(self, seq: int) -> None:
        self._broadcast.append(mav.MAVLink_mission_item_reached_message(seq))

    def quiet_until(self) -> float:
        """Until when `tick` would return nothing, if the vehicle's state does not change.

        The shell may skip ticks before this time, unless the vehicle's mode,
        arming, status or current mission item changed (a heartbeat or
        MISSION_CURRENT is then due at once): building a snapshot for nothing is
        the dearest part of a tick.
        """
        if self._broadcast or self._changed_params:
            return -math.inf
        telemetry, mission = self._telemetry.next_due(), self._mission.next_deadline()
        return mission if mission < telemetry else telemetry  # min(), without its call

    def tick(self, now: float) -> dict[int, list[Message]]:
        """Everything due at `now`, per link: telemetry, re-requests and broadcasts."""
        snapshot = self._vehicle.snapshot()
        self._note_state(snapshot, now)
        out = self._telemetry.due(now, snapshot)
        for link, reply in self._mission.tick(now):
            out.setdefault(link, []).extend(reply.messages)
            out[link].extend(self._reason(reply))
        for name, origin in self._changed_params:
            value = self._params.value_message(name)
            for link, messages in out.items():
                if link != origin:
                    messages.append(value)
        self._changed_params.clear()
        for messages in out.values():
            messages.extend(self._broadcast)
        self._broadcast.clear()
        return out

    # Handlers, each on a checked value.

    def _heartbeat(self, link: int, beat: Heartbeat, now: float) -> Reply:
        # ArduPilot's rule: a heartbeat of SYSID_MYGCS, whatever its MAV_TYPE, keeps the
        # ground-station failsafe quiet; anybody else's does not. On a link that requires
        # signing, only a signed one: anyone can send an unsigned heartbeat claiming 255.
        if beat.src[0] != int(self._params_table["SYSID_MYGCS"]):
            return Reply()
        if not beat.signed and self._signing is not None and self._signing.requires_signing(link):
            return Reply()
        self._gcs_seen(link, now)
        return Reply()

    def _gcs_seen(self, link: int, now: float) -> None:
        self._gcs_heartbeat[link] = now
        self._vehicle.note_gcs_heartbeat(now)

    def _param_list(self, _link: int, _request: object, _now: float) -> Reply:
        return Reply(list(self._params.request_list()))

    def _param_read(self, _link: int, read: ParamRequestRead, _now: float) -> Reply:
        return self._params.request_read(read)

    def _param_set(self, _link: int, request: ParamSet, _now: float) -> Reply:
        return self._params.set(request)

    def _running(self) -> bool:
        return self._vehicle.snapshot().custom_mode == AUTO

    def _mission_count(self, link: int, count: MissionCount, now: float) -> Reply:
        return self._mission.on_count(link, count, now, self._running())

    def _mission_item(self, link: int, item: MissionItemIn | GuidedTarget, now: float) -> Reply:
        if isinstance(item, GuidedTarget):
            return self._commands.on_guided_item(item)
        return self._mission.on_item(link, item, now)

    def _request_list(self, _link: int, request: MissionRequestList, _now: float) -> Reply:
        return self._mission.on_request_list(request, self._vehicle.snapshot())

    def _request_item(self, _link: int, request: MissionRequest, _now: float) -> Reply:
        return self._mission.on_request(request, self._vehicle.snapshot())

    def _mission_ack(self, link: int, ack: MissionAck, _now: float) -> Reply:
        return self._mission.on_gcs_ack(link, ack)

    def _clear_all(self, link: int, clear: MissionClearAll, _now: float) -> Reply:
        return self._mission.on_clear_all(link, clear, self._running())

    def _mission_set_current(self, _link: int, request: MissionSetCurrent, _now: float) -> Reply:
        reason = self._vehicle.set_mission_current(request.seq)
        return Reply(self._mission_current_answer(), reason)

    def _mission_current_answer(self) -> list[Message]:
        # ArduPilot answers with MISSION_CURRENT, so the GCS sees what is current now.
        answer = self._telemetry.build(mav.MAVLINK_MSG_ID_MISSION_CURRENT, self._vehicle.snapshot())
        return [] if answer is None else [answer]

    def _command(self, link: int, cmd: Command, now: float) -> Reply:
        return self._commands.handle(link, cmd, self._vehicle.snapshot(), now)

    def _set_mode(self, _link: int, request: SetMode, _now: float) -> Reply:
        return self._commands.on_set_mode(request)

    def _position_target(self, _link: int, target: PositionTarget, _now: float) -> Reply:
        return self._commands.on_set_position_target(target)

    def _manual_control(self, link: int, stick: ManualControl, now: float) -> Reply:
        if stick.target not in (0, self.sysid):
            return Reply()
        self._commands.on_manual_control(stick)
        # As ArduPilot: the ground station's stick counts as its heartbeat.
        self._gcs_seen(link, now)
        return Reply()

    def _rc_override(self, link: int, override: RcOverride, now: float) -> Reply:
        self._vehicle.rc_override(override.channels)
        # As ArduPilot: the ground station's override counts as its heartbeat.
        self._gcs_seen(link, now)
        return Reply()

    def _setup_signing(self, link: int, setup: SetupSigning, _now: float) -> Reply:
        if self._signing is None:
            reason: str | None = "SETUP_SIGNING refused: this autopilot runs without signing"
        else:
            reason = self._signing.setup(link, setup.secret_key, setup.initial_timestamp)
        if reason is None:
            return Reply()
        return Reply(self._refused(Refusal("SETUP_SIGNING", "link", reason)))

    def _timesync(self, _link: int, sync: Timesync, now: float) -> Reply:
        if sync.tc1 != 0:
            return Reply()  # an answer to somebody's request, not a request
        return Reply([mav.MAVLink_timesync_message(tc1=round(now * 1e9), ts1=sync.ts1)])

    def _request_data_stream(self, link: int, request: DataStreamRequest, now: float) -> Reply:
        # A stream with no messages here is not an error: MAVProxy asks for every stream.
        self._telemetry.schedule(link).set_stream_rate(
            request.stream_id, request.rate_hz, request.start, now
        )
        return Reply()

    def _ftp(self, _link: int, request: FtpRequest, _now: float) -> Reply:
        return Reply([ftp.reply(request.payload, request.src)])

    # Answers to refusals.

    def _refused(self, refusal: Refusal) -> list[Message]:
        """Count a refusal; the first of its kind is also said (STATUSTEXT and log line)."""
        reasons = self._refusals.setdefault(refusal.message, {})
        reasons[refusal.reason] = reasons.get(refusal.reason, 0) + 1
        return self._once(f"{refusal.message}:{refusal.reason}", SAY_SEVERITY, refusal.text)

    def _reason(self, reply: Reply) -> list[Message]:
        if reply.reason is None:
            return []
        if reply.once is not None:
            return self._once(reply.once, reply.severity, reply.reason)
        return self._text(reply.severity, reply.reason)

    def _once(self, key: str, severity: int, text: str) -> list[Message]:
        if key in self._said:
            return []
        self._said.add(key)
        self._notes.append(text)
        return self._text(severity, text)

    def _param_nak(self, _link: int, msg: Incoming, _refusal: Refusal) -> list[Message]:
        name = msg.param_id
        if not isinstance(name, str | bytes):
            return []
        return self._params.echo(char_field(name))

    def _mission_nak(self, link: int, msg: Incoming, refusal: Refusal) -> list[Message]:
        src = sender(msg)
        if msg.get_msgId() in (
            mav.MAVLINK_MSG_ID_MISSION_ITEM_INT,
            mav.MAVLINK_MSG_ID_MISSION_ITEM,
        ):
            return self._mission.on_refused_item(link, src, refusal).messages
        mission_type = getattr(msg, "mission_type", 0)
        if not (isinstance(mission_type, int) and 0 <= mission_type <= 255):
            mission_type = 0
        return [
            mav.MAVLink_mission_ack_message(src[0], src[1], refusal.mission_error, mission_type)
        ]

    def _command_nak(self, _link: int, msg: Incoming, _refusal: Refusal) -> list[Message]:
        command = msg.command
        if not (isinstance(command, int) and 0 <= command <= 0xFFFF):
            return []
        cmd = Command(command, (0.0, 0.0, 0.0, 0.0), None, None, 0.0, sender(msg))
        return CommandHandler.ack(cmd, mav.MAV_RESULT_DENIED).messages

    def _set_mode_nak(self, _link: int, msg: Incoming, _refusal: Refusal) -> list[Message]:
        return CommandHandler.ack(set_mode_command(sender(msg)), mav.MAV_RESULT_DENIED).messages

    def _set_current_nak(self, _link: int, _msg: Incoming, _refusal: Refusal) -> list[Message]:
        return self._mission_current_answer()

    # Bookkeeping.

    def _on_param_change(self, name: str, value: float) -> None:
        self._changed_params.append((name, self._handling_link))
        if name == "SYSID_THISMAV":
            # Who we are on the wire: addressing, echo detection, AUTOPILOT_VERSION.
            self.sysid = int(value)
            self._commands.sysid = self.sysid

    def _note_state(self, snapshot: VehicleSnapshot, now: float) -> None:
        """Heartbeat at once on every link after a mode, arming or status change;
        MISSION_CURRENT at once when the current item changes."""
        state = (snapshot.custom_mode, snapshot.armed, snapshot.system_status)
        if self._state is not None and state != self._state:
            for link in self.links:
                self._telemetry.schedule(link).send_now(mav.MAVLINK_MSG_ID_HEARTBEAT, now)
        self._state = state
        if self._mission_seq is not None and snapshot.mission_current != self._mission_seq:
            for link in self.links:
                self._telemetry.schedule(link).send_now(mav.MAVLINK_MSG_ID_MISSION_CURRENT, now)
        self._mission_seq = snapshot.mission_current

    def _text(self, severity: int, text: str) -> list[mav.MAVLink_statustext_message]:
        self._chunk_id = self._chunk_id % 65535 + 1
        return statustext(severity, text, self._chunk_id)


def _writes_command(msg: Incoming) -> bool:
    return getattr(msg, "command", None) not in READ_ONLY_COMMANDS
