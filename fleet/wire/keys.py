"""Every topic and Zenoh key expression of the fleet, in one place.

Nodes speak in *topics* (``robot/3/sim``); a transport maps a topic to a key expression
``fleet/<run>/<topic>``. The ``<run>`` segment keeps concurrent runs apart. Patterns use
Zenoh's chunk wildcards: ``*`` matches one chunk, ``**`` any number of chunks.

*Spatial* topics (:data:`SPATIAL`: the robots' simulator states, the agents' and UAVs' broadcasts) carry the sender's cell
(:mod:`fleet.wire.cellid`) as one more chunk, ``fleet/<run>/robot/3/sim/4_-1``, so that a robot
subscribes only to the cells around it; a subscriber to the topic pattern itself hears
every cell.
"""

from __future__ import annotations

from fleet.wire import cellid as cells

ROOT = "fleet"

# topic templates, one per message type ({robot_id} is filled from the message)
SIM = "robot/{robot_id}/sim"
TRUTH = "robot/{robot_id}/truth"
TELEMETRY = "robot/{robot_id}/telemetry"
STATS = "robot/{robot_id}/stats"
TARGET = "target/state"
IMPAIR = "control/impair"
# Chapter 3 agents (fleet.wire.agents): the broadcast of a virtual agent and its target
# estimate (spatial, like a robot's simulator state), and the agent's telemetry
AGENT_STATE = "agent/{robot_id}/state"
AGENT_TELEMETRY = "agent/{robot_id}/telemetry"
# Chapter 2 UAVs (fleet.wire.uavs): the broadcast of a UAV's phase (spatial) and its telemetry
UAV_STATE = "uav/{robot_id}/state"
UAV_TELEMETRY = "uav/{robot_id}/telemetry"
FAULT = "control/fault"
IMPAIR_LINK = "control/impair-link"


def pattern(template: str) -> str:
    """The subscription pattern that matches every topic of a template."""
    return template.replace("{robot_id}", "*")


ROBOT_SIM = pattern(SIM)
ROBOT_TRUTH = pattern(TRUTH)
ROBOT_TELEMETRY = pattern(TELEMETRY)
ROBOT_STATS = pattern(STATS)
AGENT_STATES = pattern(AGENT_STATE)
AGENT_TELEMETRIES = pattern(AGENT_TELEMETRY)
UAV_STATES = pattern(UAV_STATE)
UAV_TELEMETRIES = pattern(UAV_TELEMETRY)


SPATIAL = (SIM, AGENT_STATE, UAV_STATE)  # templates whose keys end in the sender's cell
_SPATIAL_PATTERNS = tuple(pattern(t) for t in SPATIAL)


def sim(robot_id: int) -> str:
    return SIM.format(robot_id=robot_id)


def key(run: str, topic: str) -> str:
    return f"{ROOT}/{run}/{topic}"


def is_spatial(topic: str) -> bool:
    """True for a topic (or topic pattern) of a spatial template."""
    return any(matches(p, topic) for p in _SPATIAL_PATTERNS)


def data_key(run: str, topic: str, cell: cells.Cell | None = None) -> str:
    """The key a sample on ``topic`` is published under (``cell``: a spatial topic's cell)."""
    return key(run, topic) if cell is None else f"{key(run, topic)}/{cells.chunk(cell)}"


def subscriber_key(run: str, pattern: str, cell: cells.Cell | None = None) -> str:
    """The key expression that subscribes to ``pattern``: in one cell, or (``None``) in all."""
    if not is_spatial(pattern):
        return key(run, pattern)
    return f"{key(run, pattern)}/{'**' if cell is None else cells.chunk(cell)}"


def split_key(run: str, key_expr: str) -> tuple[str, cells.Cell | None]:
    """(topic, cell) of a sample's key; ``KeyError`` if it is not of this run, ``ValueError``
    if a spatial key's cell chunk is malformed."""
    topic = topic_from_key(run, key_expr)
    head, sep, last = topic.rpartition("/")
    if sep and is_spatial(head) and not is_spatial(topic):
        return head, cells.parse_chunk(last)
    return topic, None


def topic_from_key(run: str, key_expr: str) -> str:
    prefix = f"{ROOT}/{run}/"
    if not key_expr.startswith(prefix):
        raise KeyError(key_expr)
    return key_expr[len(prefix) :]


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


def intersect(a: str, b: str) -> bool:
    """Whether some topic matches both patterns ``a`` and ``b`` (``*``, ``**`` as in :func:`matches`)."""
    return _meet(a.split("/"), b.split("/"))


def _meet(p: list[str], q: list[str]) -> bool:
    if p and p[0] == "**":
        return _meet(p[1:], q) or (bool(q) and _meet(p, q[1:]))
    if q and q[0] == "**":
        return _meet(p, q[1:]) or (bool(p) and _meet(p[1:], q))
    if not p or not q:
        return not p and not q
    return (p[0] == "*" or q[0] == "*" or p[0] == q[0]) and _meet(p[1:], q[1:])


# ----------------------------------------------------------------------------- runtime (launcher, node hosts)
# In these templates {robot_id} is filled with a *node id* (fleet.nodes.node_id).
CLOCK_TICK = "clock/tick"  # coordinator -> every node: tick k and what was sent during tick k - 1
CLOCK_VEHICLE_TICK = "clock/vehicle-tick"  # the same tick for the vehicles: their reports to the ground left out
CLOCK_DONE = "clock/done/{robot_id}"  # node -> coordinator: tick k finished, what it sent
RUNTIME_REPORT = "runtime/{robot_id}/report"  # node -> launcher, once at the end
REQUEST = "request"  # tools publish a control message at request/<topic>; the launcher forwards it
CLOCK_DONE_ALL = pattern(CLOCK_DONE)
RUNTIME_REPORT_ALL = pattern(RUNTIME_REPORT)


def request_topic(topic: str) -> str:
    """Where a tool asks the launcher to forward a control message published on ``topic``."""
    return f"{REQUEST}/{topic}"


def liveliness_pattern(run: str) -> str:
    return f"{ROOT}/{run}/alive/**"


def node_from_liveliness(run: str, key_expr: str) -> str:
    """The node name in a liveliness key (inverse of :func:`liveliness_key`)."""
    topic = topic_from_key(run, key_expr)
    if not topic.startswith("alive/"):
        raise KeyError(key_expr)
    return topic[len("alive/") :]


# positioning service (cameras and fusion center), see positioning/messages.py
POSE = "positioning/pose/{robot_id}"  # one vehicle's fixes, on its own key
POSES = pattern(POSE)
CAMERAS = "positioning/cameras"
POSITIONING_STATS = "positioning/stats"
CAMERA_CONTROL = "control/camera"

# ----------------------------------------------------------------------------- multi-host
# The router side's launcher answers queries on RUN_INFO with the run description
# (fleet.runtime.multihost). ``@run`` is a verbatim chunk: no wildcard (``fleet/**``, ``fleet/*/...``)
# matches it, so it cannot clash with any ``fleet/<run>/...`` key.
RUN_INFO = f"{ROOT}/@run"
LAUNCHER = "launcher"  # liveliness name of the router side's launcher: fleet/<run>/alive/launcher

# ----------------------------------------------------------------------------- access control
# What the router lets each participant publish (fleet.runtime.auth): a node its own topics,
# a tool only requests; the launcher (the router itself) everything, the clock alone.
TOOL_PUTS = (request_topic("control/**"),)


def own_topics(node: str, nid: int, robot_id: int | None = None) -> tuple[str, ...]:
    """The topic patterns node ``node`` (node id ``nid``) may publish on: under its name, its
    ``Done`` and report, and for a vehicle (``robot_id``) its robot's topics."""
    own = [f"{node}/**", CLOCK_DONE.format(robot_id=nid), RUNTIME_REPORT.format(robot_id=nid)]
    if robot_id is not None:
        own.append(SIM.format(robot_id=robot_id).rpartition("/")[0] + "/**")
    return tuple(dict.fromkeys(own))
