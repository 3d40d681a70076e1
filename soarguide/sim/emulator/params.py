"""Parameters as each firmware lists, encodes and sets them.

MAVLink carries every parameter value in a float field.  The firmwares
disagree on what an integer looks like there:

- ArduPilot casts (``(float)value``, ``GCS_Param.cpp``:
  ``mavlink_msg_param_value_send(..., vp->cast_to_float(type), mav_param_type(type), ...)``)
  and reports AP_Int8 / AP_Int16 / AP_Int32 as MAV_PARAM_TYPE_INT8 / INT16 / INT32;
- PX4 copies the int32 bytes into the float (``mavlink_parameters.cpp``,
  ``memcpy(&msg.param_value, &val, sizeof(int32_t))``) and reports INT32;
  AUTOPILOT_VERSION advertises MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

FLOAT = mav.MAV_PARAM_TYPE_REAL32
INT8 = mav.MAV_PARAM_TYPE_INT8
INT16 = mav.MAV_PARAM_TYPE_INT16
INT32 = mav.MAV_PARAM_TYPE_INT32


@dataclass
class Param:
    name: str
    value: float
    type: int = FLOAT


def _int_range(ptype: int) -> tuple[int, int]:
    return {INT8: (-128, 127), INT16: (-32768, 32767)}.get(ptype, (-2**31, 2**31 - 1))


class ParamTable:
    """An ordered parameter list with one firmware's encoding (``bytewise`` for PX4)."""

    def __init__(self, params: list[Param], bytewise: bool) -> None:
        self._params = {p.name: p for p in params}
        self._order = [p.name for p in params]
        self.bytewise = bytewise

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, name: str) -> bool:
        return name in self._params

    def get(self, name: str) -> float:
        return self._params[name].value

    def index(self, name: str) -> int:
        return self._order.index(name)

    def by_index(self, i: int) -> Param | None:
        return self._params[self._order[i]] if 0 <= i < len(self._order) else None

    def lookup(self, name: str) -> Param | None:
        return self._params.get(name)

    def encode(self, p: Param) -> float:
        """The float that goes into PARAM_VALUE.param_value."""
        if p.type == FLOAT:
            return float(p.value)
        if self.bytewise:
            return struct.unpack("<f", struct.pack("<i", int(p.value)))[0]
        return float(int(p.value))

    def decode(self, p: Param, wire_value: float) -> float | None:
        """The value a PARAM_SET carries for ``p``; None when it is not a valid value."""
        if p.type == FLOAT:
            return float(wire_value) if math.isfinite(wire_value) else None
        if self.bytewise:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        if not math.isfinite(wire_value):
            return None
        lo, hi = _int_range(p.type)
        # ArduPilot's AP_Param::set_value casts the float; values outside the type are clamped here
        # rather than wrapped, which is what the range checks of the GCS would give in practice.
        return float(max(lo, min(hi, int(round(wire_value)))))

    def set(self, name: str, value: float) -> None:
        self._params[name].value = value
