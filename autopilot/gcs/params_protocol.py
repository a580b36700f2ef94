"""The MAVLink parameter protocol over `autopilot.params.Params`.

Every value travels as MAV_PARAM_TYPE_REAL32 (ArduPilot's C-cast encoding of a
float), the index of a name is its place in the table, and param_count is fixed.
A refused PARAM_SET is echoed with the value still stored, which is what a
ground station needs to see that the set did not take, plus a reason. The
requests arrive checked (`inbound.py`): a name of the table, a value its spec
accepts.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.inbound import ParamRequestRead, ParamSet
from autopilot.gcs.wire import Reply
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

    def request_read(self, read: ParamRequestRead) -> Reply:
        return Reply([self.value_message(read.name)])

    def set(self, request: ParamSet) -> Reply:
        """Store a checked value; the echo carries what is stored (MAVSDK compares it)."""
        reason = self._params.set(request.name, request.value)
        return Reply([self.value_message(request.name)], reason)

    def echo(self, name: str) -> list[mav.MAVLink_param_value_message]:
        """A refused PARAM_SET's answer: the value still stored, if `name` is a parameter."""
        return [self.value_message(name)] if name in self._params else []
