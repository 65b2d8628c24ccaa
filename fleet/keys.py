"""Every topic and Zenoh key expression of the fleet, in one place.

Nodes speak in *topics* (``robot/3/sim``); a transport maps a topic to a key expression
``fleet/<run>/<topic>``. The ``<run>`` segment keeps concurrent runs apart. Patterns use
Zenoh's chunk wildcards: ``*`` matches one chunk, ``**`` any number of chunks.
"""

from __future__ import annotations

from fleet import messages as m

ROOT = "fleet"

TARGET = "target/state"
FIXES = "positioning/fixes"
IMPAIR = "control/impair"

ROBOT_SIM = "robot/*/sim"
ROBOT_TRUTH = "robot/*/truth"
ROBOT_TELEMETRY = "robot/*/telemetry"
ROBOT_STATS = "robot/*/stats"


def sim(robot_id: int) -> str:
    return f"robot/{robot_id}/sim"


_ROBOT_TOPIC = {m.SimState: "sim", m.Truth: "truth", m.Telemetry: "telemetry", m.RadioStats: "stats"}
_FIXED_TOPIC = {m.TargetState: TARGET, m.PoseFixes: FIXES, m.Impair: IMPAIR}
_TYPE_OF_LEAF = {leaf: cls for cls, leaf in _ROBOT_TOPIC.items()}
_TYPE_OF_FIXED = {topic: cls for cls, topic in _FIXED_TOPIC.items()}


def topic_of(msg: m.Message) -> str:
    """The topic a message is published on."""
    leaf = _ROBOT_TOPIC.get(type(msg))
    if leaf is not None:
        return f"robot/{msg.robot_id}/{leaf}"
    return _FIXED_TOPIC[type(msg)]


def type_of(topic: str) -> tuple[type, int | None]:
    """Expected message type of a topic and, for robot topics, the robot id the key names.

    Raises ``KeyError`` for a topic the fleet does not use.
    """
    parts = topic.split("/")
    if len(parts) == 3 and parts[0] == "robot" and parts[2] in _TYPE_OF_LEAF:
        if not parts[1].isdigit():
            raise KeyError(topic)
        return _TYPE_OF_LEAF[parts[2]], int(parts[1])
    return _TYPE_OF_FIXED[topic], None


def check_sender(topic: str, msg: m.Message) -> bool:
    """True if the message's type and sender id agree with the topic it arrived on."""
    try:
        tp, rid = type_of(topic)
    except KeyError:
        return False
    return isinstance(msg, tp) and (rid is None or msg.robot_id == rid)


def key(run: str, topic: str) -> str:
    return f"{ROOT}/{run}/{topic}"


def topic_from_key(run: str, key_expr: str) -> str:
    prefix = f"{ROOT}/{run}/"
    if not key_expr.startswith(prefix):
        raise KeyError(key_expr)
    return key_expr[len(prefix):]


def clock_key(run: str, what: str) -> str:
    """Lockstep clock keys: ``clock/tick`` (coordinator -> all), ``clock/done/<node>``."""
    return f"{ROOT}/{run}/clock/{what}"


def liveliness_key(run: str, node: str) -> str:
    return f"{ROOT}/{run}/alive/{node}"


def matches(pattern: str, topic: str) -> bool:
    """Chunk-wise match with Zenoh's ``*`` (one chunk) and ``**`` (zero or more chunks)."""
    return _match(pattern.split("/"), topic.split("/"))


def _match(p: list[str], t: list[str]) -> bool:
    if not p:
        return not t
    if p[0] == "**":
        return any(_match(p[1:], t[i:]) for i in range(len(t) + 1))
    if not t:
        return False
    return (p[0] == "*" or p[0] == t[0]) and _match(p[1:], t[1:])
