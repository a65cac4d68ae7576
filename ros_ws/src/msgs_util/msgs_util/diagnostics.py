"""``diagnostic_msgs/DiagnosticArray`` <-> :class:`Status`: what every node reports on
``/diagnostics`` (levels, messages and key/value pairs)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from msgs_util.convert import ConversionError, stamp_msg, stamp_ns

OK, WARN, ERROR, STALE = 0, 1, 2, 3


@dataclass
class Status:
    """One ``diagnostic_msgs/DiagnosticStatus``; ``values`` as strings once decoded."""

    name: str
    level: int = OK
    message: str = ""
    values: Mapping[str, object] = field(default_factory=dict)
    hardware_id: str = ""

    def number(self, key: str) -> float:
        """The value ``key`` as a float (KeyError when absent)."""
        return float(self.values[key])


def _text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


def diagnostics_msg(ns: int, statuses: Sequence[Status]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = stamp_msg(ns)
    for st in statuses:
        if st.level not in (OK, WARN, ERROR, STALE):
            raise ConversionError(f"diagnostic level must be 0..3, got {st.level!r}")
        msg.status.append(
            DiagnosticStatus(
                level=bytes([st.level]),
                name=st.name,
                message=st.message,
                hardware_id=st.hardware_id,
                values=[KeyValue(key=k, value=_text(v)) for k, v in st.values.items()],
            )
        )
    return msg


def diagnostics_of(msg: DiagnosticArray) -> tuple[int, list[Status]]:
    if not isinstance(msg, DiagnosticArray):
        raise ConversionError(f"expected diagnostic_msgs/DiagnosticArray, got {type(msg).__name__}")
    out = []
    for st in msg.status:
        level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
        values = {kv.key: kv.value for kv in st.values}
        out.append(Status(st.name, level, st.message, values, st.hardware_id))
    return stamp_ns(msg.header.stamp), out
