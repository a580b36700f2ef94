"""The MAVLink parameter protocol over `autopilot.params.Params`.

Every value travels as MAV_PARAM_TYPE_REAL32 (ArduPilot's C-cast encoding of a
float), the index of a name is its place in the table, and param_count is fixed.
A refused PARAM_SET is echoed with the value still stored, which is what a
ground station needs to see that the set did not take, plus a reason.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.wire import Reply, char_field
from autopilot.params import Params

REAL32 = mav.MAV_PARAM_TYPE_REAL32


class ParamsProtocol:
    """Answers PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET.

    Each handler returns a `Reply` for the requesting link; a refusal carries its reason.
    """

    def __init__(self, params: Params) -> None:
        self._params = params

    def value_message(self, name: str) -> mav.MAVLink_param_value_message:
        return mav.MAVLink_param_value_message(
            param_id=name.encode("ascii"),
            param_value=self._params[name],
            param_type=REAL32,
            param_count=len(self._params),
            param_index=self._params.index(name),
        )

    def request_list(self) -> list[mav.MAVLink_param_value_message]:
        return [self.value_message(name) for name in self._params.names]

    def request_read(self, msg: mav.MAVLink_param_request_read_message) -> Reply:
        if msg.param_index >= 0:
            names = self._params.names
            if msg.param_index >= len(names):
                return Reply(
                    reason=f"param index {msg.param_index} out of range 0..{len(names) - 1}"
                )
            return Reply([self.value_message(names[msg.param_index])])
        name = char_field(msg.param_id)
        if name not in self._params:
            return Reply(reason=f"{name}: no such parameter")
        return Reply([self.value_message(name)])

    def set(self, msg: mav.MAVLink_param_set_message) -> Reply:
        name = char_field(msg.param_id)
        if name not in self._params:
            return Reply(reason=f"{name}: no such parameter")
        if msg.param_type not in (REAL32, 0):
            # 0 is what some tools send; every other type would be a different encoding.
            refusal = f"{name}: param_type {msg.param_type} refused, send REAL32 (9)"
            return Reply([self.value_message(name)], refusal)
        reason = self._params.set(name, float(msg.param_value))
        return Reply([self.value_message(name)], reason)
