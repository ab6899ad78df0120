"""The trace columns in groups, one topic each, for the MCAP export (trace/mcap_export.py) and the
live view (live/view.py).

Each group is a ROS 2 message type shipped in trace/msg/ (package `passivelink_msgs`): a
std_msgs/Header, then one float64 per column in SI units (core/layout.TRACE, docs/trace.md),
named as the column in lower case (ROS 2 field names are lower case: `E_Bact` is `e_bact`).
NaN where a controller lacks the signal, as in the trace.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources


@dataclass(frozen=True)
class SignalGroup:
    topic: str  # e.g. /passivelink/positions
    msg: str  # ROS 2 type, e.g. passivelink_msgs/msg/Positions
    columns: tuple[str, ...]  # trace columns, in message field order

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(field_name(c) for c in self.columns)

    def msgdef(self) -> str:
        """The .msg text shipped in trace/msg/ for this type."""
        return msg_text(self.msg.rsplit("/", 1)[1])


def field_name(column: str) -> str:
    """ROS 2 field name of a trace column (lower case)."""
    return column.lower()


def _g(name: str, *columns: str) -> SignalGroup:
    return SignalGroup(f"/passivelink/{name.lower()}", f"passivelink_msgs/msg/{name}", columns)


SIGNAL_GROUPS: tuple[SignalGroup, ...] = (
    _g("Positions", "x_m", "x_s", "x_sd", "x_ref"),
    _g("Velocities", "v_m", "v_s", "r_m", "r_sd", "r_sm"),
    _g("Forces", "f_h", "f_e", "f_fb", "f_s"),
    _g("Powers", "P_m", "P_s", "P_m_obs", "P_s_obs", "P_ch_m", "P_ch_s"),
    _g("Energies", "E_m", "E_s", "E_m_obs", "E_s_obs", "E_Bact"),
    _g("PassivityControl", "alpha", "beta", "B_act"),
    _g("Delays", "T1", "T2", "Tdot1", "Tdot2", "delay_fwd", "delay_bwd"),
    _g("Waves", "wave_u", "wave_v"),
)
# Columns no group holds (the time, and any a controller declares itself) go to this topic as
# parallel name / value arrays.
EXTRA = SignalGroup("/passivelink/extra", "passivelink_msgs/msg/NamedValues", ())
GROUPED = frozenset(c for g in SIGNAL_GROUPS for c in g.columns) | {"t"}

HEADER = "std_msgs/Header"
_SEP = "=" * 80


def msg_text(name: str) -> str:
    return resources.files(__package__).joinpath("msg", f"{name}.msg").read_text()


def full_msgdef(group: SignalGroup) -> str:
    """The message definition with its dependencies appended, as ROS 2 bags store it (MSG: blocks)."""
    return "\n".join([group.msgdef().rstrip(), _SEP, f"MSG: {HEADER}", msg_text("Header").rstrip(), _SEP,
                      "MSG: builtin_interfaces/Time", msg_text("Time").rstrip(), ""])


def stamp(t_s: float) -> dict:
    """builtin_interfaces/Time of a time in seconds (>= 0)."""
    ns = int(round(t_s * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
