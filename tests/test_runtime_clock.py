"""The runtime's transport-free parts: node ids, manifests, the lockstep barrier, the
realtime clock and a node host's input counting (driven with a fake bus)."""

from __future__ import annotations

import collections
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet import nodes
from fleet.runtime.clock import Lockstep, Realtime
from fleet.runtime.host import Host
from fleet.runtime.transport import Outgoing, Received, run_limits
from fleet.scenario import load
from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire import runtime as rm


def test_node_ids_round_trip():
    assert nodes.node_id("target") == 0 and nodes.node_id("positioning") == 1
    assert nodes.node_id("robot", 7) == 9 and nodes.node_name(9) == "robot/7"
    assert nodes.node_name(-1) == "recorder"
    for kind, i in (("target", 0), ("positioning", 0), ("robot", 0), ("robot", 41)):
        nid = nodes.node_id(kind, i)
        assert nodes.node_name(nid) == (f"robot/{i}" if kind == "robot" else kind)


def test_runtime_messages_codec_and_sender_check():
    d = rm.Done(5, 12, False, ((m.SimState.TYPE, 3, -1, 1), (m.Truth.TYPE, 3, -1, 1)))
    assert m.decode(m.encode(d)) == d
    assert m.topic_of(d) == "clock/done/5"
    assert m.check_sender("clock/done/5", d) and not m.check_sender("clock/done/6", d)
    t = rm.Tick(3, False, 0.0, 1.0, ((m.TargetState.TYPE, -1, -1, 1),))
    assert m.decode(m.encode(t)) == t and m.check_sender(keys.CLOCK_TICK, t)
    r = rm.NodeReport(2, 100, 1.5, 80.0, 30.0, 0, 0, 0.0, 0.3, 0.25, 0.2, 500, 3, 12)
    assert m.decode(m.encode(r)) == r and m.topic_of(r) == "runtime/2/report"


def test_the_recorder_hears_every_data_topic_and_no_runtime_topic():
    import positioning.service  # noqa: F401  (registers the positioning messages)

    pats = rm.data_patterns()
    for topic in (
        "robot/3/sim",
        "robot/3/truth",
        "robot/3/telemetry",
        "robot/3/stats",
        "target/state",
        "positioning/pose/3",
        "control/impair",
    ):
        assert any(keys.matches(p, topic) for p in pats), topic
    for topic in ("clock/tick", "clock/done/4", "runtime/4/report"):
        assert not any(keys.matches(p, topic) for p in pats), topic


def test_manifest_topics_and_merge():
    sim = m.SimState(3, 1, 0.05, 0, 0, 0, 0, 0, 0, 0)
    tgt = m.TargetState(1, 0.05, 0, 0, 0, 1, 0)
    assert rm.manifest_entry(sim) == (m.SimState.TYPE, 3)
    assert rm.manifest_entry(tgt) == (m.TargetState.TYPE, -1)
    assert rm.manifest_topic(*rm.manifest_entry(sim)) == m.topic_of(sim)
    assert rm.manifest_topic(*rm.manifest_entry(tgt)) == m.topic_of(tgt)
    a = ((1, 3, -1, 1), (2, 3, -1, 1))
    b = ((2, 3, -1, 2), (4, -1, -1, 1))
    assert rm.merge([a, b]) == rm.merge([b, a]) == ((1, 3, -1, 1), (2, 3, -1, 3), (4, -1, -1, 1))


_PART = st.lists(st.tuples(st.integers(0, 3), st.integers(-2, 3), st.integers(-1, 2), st.integers(-2, 3)), max_size=6)


@given(st.lists(_PART, max_size=5))
@settings(max_examples=300, deadline=None)
def test_merge_sums_each_type_id_and_cell_whatever_the_order(parts):
    """The reports' manifests summed record by record, sorted, in any order of the parts and
    of the records in each (the merge skips the sum where no key repeats: the same result)."""
    tot = collections.Counter()
    for part in parts:
        for t, r, cell, c in part:
            tot[(t, r, cell)] += c
    want = tuple((*key, c) for key, c in sorted(tot.items()))
    assert rm.merge(parts) == rm.merge([tuple(reversed(p)) for p in reversed(parts)]) == want


def test_lockstep_barrier_waits_for_every_member():
    ls = Lockstep(ticks=3, members={0, 1, 2}, tick_s=0.05)
    step = ls.start()
    assert step.tick.tick == 0 and not step.tick.final and step.tick.manifest == ()
    assert ls.on_done(rm.Done(0, 0, False, ((4, -1, -1, 1),))) is None
    assert ls.on_done(rm.Done(1, 0, False, ())) is None
    assert ls.on_done(rm.Done(1, 0, False, ())) is None  # a duplicate changes nothing
    assert ls.on_done(rm.Done(2, 1, False, ())) is None  # the wrong tick is ignored
    step = ls.on_done(rm.Done(2, 0, False, ((1, 0, -1, 1), (2, 0, -1, 1))))
    assert step.tick.tick == 1 and step.tick.manifest == ((1, 0, -1, 1), (2, 0, -1, 1), (4, -1, -1, 1))
    for n in (0, 1, 2):
        step = ls.on_done(rm.Done(n, 1, False, ())) or step
    assert step.tick.tick == 2
    for n in (0, 1, 2):
        step = ls.on_done(rm.Done(n, 2, False, ())) or step
    assert step.tick.final and step.tick.tick == 3 and ls.finished and ls.completed == 3


def test_lockstep_drops_a_dead_node():
    ls = Lockstep(ticks=10, members={0, 1, 2}, tick_s=0.05)
    ls.start()
    ls.on_done(rm.Done(0, 0, False, ()))
    ls.on_done(rm.Done(2, 0, False, ((1, 0, -1, 1),)))
    step = ls.drop(1)  # node 1 dies mid-tick: the barrier completes without it
    assert step.tick.tick == 1 and step.tick.manifest == ((1, 0, -1, 1),)
    assert ls.members == {0, 2}


def test_lockstep_forwards_control_messages_at_their_tick():
    ls = Lockstep(ticks=100, members={0}, tick_s=0.05)
    imp = m.Impair(loss=0.5)
    ls.request(imp, at_s=0.1)  # tick 2
    step = ls.start()
    assert step.controls == ()
    step = ls.on_done(rm.Done(0, 0, False, ()))
    assert step.tick.tick == 1 and step.controls == ()
    step = ls.on_done(rm.Done(0, 1, False, ()))
    assert step.tick.tick == 2 and step.controls == (imp,)
    assert step.tick.manifest == ((m.Impair.TYPE, -1, -1, 1),)
    ls.request(imp)  # as soon as possible: the next tick
    step = ls.on_done(rm.Done(0, 2, False, ()))
    assert step.tick.tick == 3 and step.controls == (imp,)
    assert [k for k, _ in ls.forwarded] == [2, 3]


def test_lockstep_stop_and_cut():
    ls = Lockstep(ticks=100, members={0, 1}, tick_s=0.05)
    ls.start()
    ls.on_done(rm.Done(0, 0, False, ()))
    assert ls.stop() is None  # the tick in flight completes first
    step = ls.on_done(rm.Done(1, 0, False, ()))
    assert step.tick.final and step.tick.tick == 1 and ls.completed == 1
    ls = Lockstep(ticks=100, members={0, 1}, tick_s=0.05)
    ls.start()
    ls.on_done(rm.Done(0, 0, False, ()))
    step = ls.cut()
    assert step.tick.final and step.tick.tick == 0 and ls.completed == 0


def test_realtime_clock():
    rt = Realtime(epoch_s=100.0, tick_s=0.05, rate=2.0)
    assert rt.period_s == pytest.approx(0.025)
    assert rt.due(4) == pytest.approx(100.1)
    assert rt.tick_at(99.0) == -1 and rt.tick_at(100.0) == 0 and rt.tick_at(100.051) == 2
    rt.ended(0, 100.02)  # before tick 1 was due: on time
    assert rt.misses == 0
    rt.ended(1, 100.06)  # tick 2 was due at 100.05
    assert rt.misses == 1 and rt.max_late_s == pytest.approx(0.01)


def test_an_overloaded_realtime_run_says_why_and_a_run_that_kept_up_says_nothing():
    from fleet.runtime.collector import OVERLOAD_LAG_S, OVERLOAD_MISS, overload

    assert overload(OVERLOAD_MISS, OVERLOAD_MISS, OVERLOAD_LAG_S, 0) == []  # at the thresholds: kept up
    assert overload(0.33, 0.0, 0.4, 0) == ["33% of the vehicles' ticks late"]
    assert overload(0.0, 0.97, 0.0, 0) == ["97% of a service's ticks late"]
    assert overload(0.0, 0.0, 12.5, 0) == ["truth up to 12.5 s behind the clock"]
    assert len(overload(0.5, 0.5, 20.0, 3)) == 4 and overload(0, 0, 0, 3) == ["3 final reports lost"]


def test_the_services_every_vehicle_waits_for_run_at_the_launchers_priority():
    from fleet.runtime.host import NODE_NICE, node_nice

    niceness = {name: node_nice(nodes.kind(name)) for name in ("robot", "agent", "uav", "positioning", "target", "recorder")}
    assert niceness == {
        "robot": NODE_NICE,
        "agent": NODE_NICE,
        "uav": NODE_NICE,
        "positioning": 0,
        "target": 0,
        "recorder": NODE_NICE,
    }
    assert NODE_NICE > 0


# ----------------------------------------------------------------------------- a host on a fake bus


class FakeBus:
    def __init__(self):
        self.inbox: list[Received] = []
        self.sent: list[tuple[m.Message, int | None]] = []
        self.events: list[tuple[str, m.Message]] = []  # ("ready" | "sent", message), in order
        self.malformed = 0
        self.malformed_by_cause = collections.Counter()
        self.received: dict[str, int] = {}
        self.cell_changes = 0

    def poll(self, timeout_s, wake_only=False, data_wakes=False):
        out, self.inbox = self.inbox, []
        return out

    def publish(self, msg, k=None):
        self.put(self.prepare(msg, k))
        return m.topic_of(msg), None

    def prepare(self, msg, k=None):
        self.events.append(("ready", msg))
        return Outgoing(None, msg, k, m.topic_of(msg), None)  # the message and its stamp, sent by put

    def put(self, out):
        self.events.append(("sent", out.payload))
        self.sent.append((out.payload, out.attachment))

    def flush(self):
        self.sent.append(("flush", None))

    def drop(self, cause, key, detail=""):
        self.malformed += 1
        self.malformed_by_cause[cause] += 1


class EchoNode:
    """Subscribes to robot sims; returns one SimState per tick and records its inboxes."""

    kind = "robot"

    def __init__(self, rid):
        self.name, self.rid = f"robot/{rid}", rid
        self.subscriptions = (keys.ROBOT_SIM,)
        self.inboxes: list[list[m.Message]] = []

    def tick(self, k, inbox):
        self.inboxes.append(inbox)
        return [m.SimState(self.rid, k + 1, 0.0, 0, 0, 0, 0, 0, 0, 0), m.Truth(self.rid, k + 1, 0.0, 0, 0, 0, 0, 0)]

    def finish(self):
        return []


class _Stop:
    flag = False


def _sim(rid, k):
    return m.SimState(rid, k + 1, 0.0, float(rid), 0, 0, 0, 0, 0, 0)


def test_host_waits_for_the_manifest_whatever_the_arrival_order(monkeypatch):
    import os

    from fleet.scenario import load

    s = load("ch4-flock-30").replace(run={"robots": 3, "duration_s": 1.0})
    bus, node = FakeBus(), EchoNode(0)
    host = Host(node, nodes.node_id("robot", 0), s, bus, clock="lockstep", stop=_Stop(), parent_pid=os.getppid())
    # tick 0: nothing listed; the initial inbox (target state) is not a robot topic here
    host.pending.append(rm.Tick(0, False, 0.0, 1.0, ()))
    inbox = host.inputs(host.pending[0])
    assert inbox == []
    # tick 1 says robots 1 and 2 each sent one sim in tick 0, and robot 2 one truth (not wanted)
    t1 = rm.Tick(1, False, 0.0, 1.0, ((m.SimState.TYPE, 1, -1, 1), (m.SimState.TYPE, 2, -1, 1), (m.Truth.TYPE, 2, -1, 1)))
    bus.inbox = [Received("robot/2/sim", _sim(2, 0), 0)]  # robot 1's sim is late
    host.receive(0.0)
    assert host.inputs(t1) is None
    bus.inbox = [Received("robot/1/sim", _sim(1, 1), 1)]  # tick-1 data of a fast node: not for tick 1
    host.receive(0.0)
    assert host.inputs(t1) is None and "robot/1/sim 0/1" in host.missing(t1)
    bus.inbox = [Received("robot/1/sim", _sim(1, 0), 0)]
    host.receive(0.0)
    inbox = host.inputs(t1)
    assert [msg.robot_id for msg in inbox] == [1, 2]  # canonical order, not arrival order
    # a sample without a stamp is dropped and counted
    bus.inbox = [Received("robot/1/sim", _sim(1, 0), None)]
    host.receive(0.0)
    assert bus.malformed == 1


def test_host_stops_at_a_final_tick_even_with_a_tick_waiting():
    import os

    from fleet.scenario import load

    s = load("ch4-flock-30").replace(run={"robots": 2, "duration_s": 1.0})
    bus, node = FakeBus(), EchoNode(0)
    host = Host(node, nodes.node_id("robot", 0), s, bus, clock="lockstep", stop=_Stop(), parent_pid=os.getppid())
    bus.inbox = [
        Received(keys.CLOCK_TICK, rm.Tick(0, False, 0.0, 1.0, ((m.SimState.TYPE, 1, -1, 1),)), None),
        Received(keys.CLOCK_TICK, rm.Tick(0, True, 0.0, 1.0, ()), None),
    ]
    host.lockstep()  # tick 0 never gets its input: the run was cut
    assert node.inboxes == [] and host.final_tick == 0


def test_host_runs_ticks_and_reports_counts():
    import os

    from fleet.scenario import load

    s = load("ch4-flock-30").replace(run={"robots": 2, "duration_s": 0.1})  # 2 ticks
    bus, node = FakeBus(), EchoNode(0)
    host = Host(node, nodes.node_id("robot", 0), s, bus, clock="lockstep", stop=_Stop(), parent_pid=os.getppid())
    bus.inbox = [Received(keys.CLOCK_TICK, rm.Tick(0, False, 0.0, 1.0, ()), None)]
    tick1 = Received(keys.CLOCK_TICK, rm.Tick(1, False, 0.0, 1.0, ((m.SimState.TYPE, 0, -1, 1),)), None)
    later = [[tick1], [Received("robot/0/sim", _sim(0, 0), 0)]]  # tick 1 waits for the sim

    # the coordinator: tick k + 1 only after done(k), as the clock sends them
    def poll(timeout_s, wake_only=False, data_wakes=False):
        out, bus.inbox = bus.inbox, []
        done = {x.tick for x, _ in bus.sent if isinstance(x, rm.Done)}
        if not out and 1 in done:
            out = [Received(keys.CLOCK_TICK, rm.Tick(2, True, 0.0, 1.0, ()), None)]
        elif not out and 0 in done and later:
            out = later.pop(0)
        return out

    bus.poll = poll
    host.lockstep()
    host.finish()
    assert len(node.inboxes) == 2 and [x.robot_id for x in node.inboxes[1]] == [0]
    dones = [msg for msg, _ in bus.sent if isinstance(msg, rm.Done)]
    assert [(d.tick, d.final) for d in dones] == [(0, False), (1, False), (2, True)]
    assert bus.sent[-2][0] is dones[-1] and bus.sent[-1][0] == "flush"  # the last samples are flushed, then the session may close
    assert dones[0].counts == ((m.SimState.TYPE, 0, -1, 1), (m.Truth.TYPE, 0, -1, 1))
    totals = dict(((t, r), c) for t, r, _, c in dones[-1].counts)
    assert totals[(m.SimState.TYPE, 0)] == 2 and totals[(rm.NodeReport.TYPE, nodes.node_id("robot", 0))] == 1
    stamps = {k for msg, k in bus.sent if isinstance(msg, m.SimState)}
    assert stamps == {0, 1}
    # a tick's outputs and its Done all made ready, then sent back to back (one batch for Zenoh)
    tick0 = bus.events[: bus.events.index(("sent", dones[0])) + 1]
    assert [e for e, _ in tick0] == ["ready"] * 3 + ["sent"] * 3 and [x for _, x in tick0[3:]] == [x for _, x in tick0[:3]]
    report = [msg for msg, _ in bus.sent if isinstance(msg, rm.NodeReport)][0]
    assert report.ticks == 2 and math.isfinite(report.cpu_s)


def test_a_member_that_finds_several_ticks_queued_runs_the_newest_only():
    """A barrier member holds one tick at a time; several queued means the clock went on
    without it (it hung and was dropped): it skips to the newest, as a hung process would."""
    import os

    from fleet.scenario import load

    s = load("ch4-flock-30").replace(run={"robots": 2, "duration_s": 1.0})
    bus, node = FakeBus(), EchoNode(0)
    host = Host(node, nodes.node_id("robot", 0), s, bus, clock="lockstep", stop=_Stop(), parent_pid=os.getppid())
    bus.inbox = [Received(keys.CLOCK_TICK, rm.Tick(k, False, 0.0, 1.0, ()), None) for k in (3, 4, 5)]

    def poll(timeout_s, wake_only=False, data_wakes=False):  # the final tick once the newest is done
        out, bus.inbox = bus.inbox, []
        if not out and any(isinstance(x, rm.Done) for x, _ in bus.sent):
            out = [Received(keys.CLOCK_TICK, rm.Tick(6, True, 0.0, 1.0, ()), None)]
        return out

    bus.poll = poll
    host.lockstep()
    assert [d.tick for d, _ in bus.sent if isinstance(d, rm.Done)] == [5] and host.skipped == 2


# ----------------------------------------------------------------------------- what a node waits for

_SCENARIO = load("ch4-flock-30")
_TYPES = (m.SimState.TYPE, m.Truth.TYPE, m.Telemetry.TYPE, m.TargetState.TYPE, m.Impair.TYPE, m.PoseFix.TYPE, m.RadioStats.TYPE)
_PATTERNS = (
    keys.ROBOT_SIM,
    keys.ROBOT_TRUTH,
    keys.TARGET,
    keys.IMPAIR,
    "robot/3/truth",
    "robot/3/*",
    "robot/*/stats",
    "robot/**",
    "**",
    "positioning/pose/2",
    "positioning/pose/7",
    "positioning/*/5",
    "positioning/pose/x",
    "**/5",
    "positioning/**/5",
)


def _wanted_by_rule(inbox, manifest, ids):
    """The rule the walk must equal: every record whose topic a subscription matches, in its
    area (a spatial record's cell among ``ids``), counted per topic in manifest order."""
    counts = {}
    for typ, rid, cell, c in manifest:
        topic = rm.manifest_topic(typ, rid)
        if inbox.wants(topic) and (ids is None or cell < 0 or cell in ids):
            counts[topic] = counts.get(topic, 0) + c
    return list(counts.items())


# manifest records (type, robot id, cell id, count), subscriptions and areas (cell ids) to walk
_RECORDS = st.lists(
    st.tuples(st.sampled_from(_TYPES), st.sampled_from((0, 2, 3, 5, 7)), st.sampled_from((-1, 5, 6, 7)), st.integers(1, 3)),
    min_size=1,
    max_size=40,
)
_SUBS = st.lists(st.sampled_from(_PATTERNS), min_size=1, max_size=3, unique=True)
_AREA = st.none() | st.frozensets(st.sampled_from((5, 6, 7)))


@given(recs=_RECORDS, subs=_SUBS, area=_AREA)
@settings(max_examples=500, deadline=None)
def test_the_manifest_walk_counts_what_the_subscriptions_match(recs, subs, area):
    """:meth:`Inbox.wanted` skips the records of types and ids no subscription can match by
    bisection; what it counts is the plain rule's, record by record, for any subscriptions
    (wildcards over the id, over other chunks, exact ids) and any area."""
    from fleet.runtime.inbox import Inbox

    node = EchoNode(0)
    node.subscriptions = tuple(subs)
    inbox = Inbox(node, _SCENARIO, FakeBus())
    manifest = rm.merge([tuple(recs)])
    got = inbox._walk(manifest, area)  # area: the cell ids of the node's area
    assert got == _wanted_by_rule(inbox, manifest, area)
    assert inbox._walk(manifest, area) == got  # and again, from the caches


@given(recs=_RECORDS, subs=_SUBS, area=_AREA)
@settings(max_examples=500, deadline=None)
def test_a_node_that_hears_no_ground_topic_waits_for_the_same_in_the_vehicles_tick(recs, subs, area):
    """The vehicles' tick leaves out the records of the ground types (truth, telemetry, radio
    counters) and nothing else; a node whose subscriptions take none of them
    (:func:`fleet.wire.runtime.hears_ground`) waits for exactly what it waits for in the whole
    tick; one that takes some is told so (and listens to the whole tick)."""
    from fleet.runtime.inbox import Inbox

    node = EchoNode(0)
    node.subscriptions = tuple(subs)
    inbox = Inbox(node, _SCENARIO, FakeBus())
    manifest = rm.merge([tuple(recs)])
    short = rm.vehicle_manifest(manifest)
    ground = {m.Truth.TYPE, m.Telemetry.TYPE, m.RadioStats.TYPE}
    assert short == tuple(r for r in manifest if r[0] not in ground)
    full, part = inbox._walk(manifest, area), inbox._walk(short, area)
    if not rm.hears_ground(subs):
        assert part == full
    elif full != part:
        assert any(rm.manifest_topic(t, r) in dict(full) for t, r, _, _ in manifest if t in ground)


def test_vehicles_listen_to_the_vehicles_tick_unless_they_subscribe_to_a_ground_topic():
    from fleet.runtime.host import tick_topic

    robot = nodes.build("robot", _SCENARIO, 0, 3, None)
    assert tick_topic(robot) == keys.CLOCK_VEHICLE_TICK
    robot.subscriptions = robot.subscriptions + ("robot/4/*",)  # takes robot/4/truth, a ground topic
    assert tick_topic(robot) == keys.CLOCK_TICK
    assert tick_topic(nodes.build("positioning", _SCENARIO, 0, 0, None)) == keys.CLOCK_TICK  # not a vehicle
    t = rm.Tick(7, False, 0.0, 1.0, ((m.SimState.TYPE, 3, 5, 1), (m.Truth.TYPE, 3, -1, 1), (m.PoseFix.TYPE, 3, -1, 1)))
    v = rm.vehicle_tick(t)
    assert isinstance(v, rm.Tick) and m.topic_of(v) == keys.CLOCK_VEHICLE_TICK and m.decode(m.encode(v)) == v
    assert (v.tick, v.final, v.manifest) == (7, False, ((m.SimState.TYPE, 3, 5, 1), (m.PoseFix.TYPE, 3, -1, 1)))


def test_a_published_tick_lists_one_message_for_each_robot_as_one_record_and_the_robots_without():
    """A fix for 28 of 30 robots and every robot's truth leave, in the whole tick, one EVERY
    record of truth and one of fixes with two records of -1; in the vehicles' tick the same
    without the truth (a ground type). The run's checks accept both, the codec gives them
    back, and robot 4, not seen, waits for no fix where robot 3 waits for its own."""
    from fleet.runtime.inbox import Inbox
    from fleet.wire.limits import check

    fixes = tuple((m.PoseFix.TYPE, r, -1, 1) for r in range(30) if r not in (4, 17))
    truths = tuple((m.Truth.TYPE, r, -1, 1) for r in range(30))
    t = rm.Tick(7, False, 0.0, 1.0, rm.merge([fixes, truths, ((m.SimState.TYPE, 3, 5, 1),)]))
    whole, v = rm.published(t, 30)
    P = m.PoseFix.TYPE
    fixed = [(m.SimState.TYPE, 3, 5, 1), (P, rm.EVERY, -1, 1), (P, 4, -1, -1), (P, 17, -1, -1)]
    assert whole.manifest == tuple(sorted([*fixed, (m.Truth.TYPE, rm.EVERY, -1, 1)])) and (whole.tick, v.tick) == (7, 7)
    assert v.manifest == tuple(sorted(fixed)) and m.topic_of(v) == keys.CLOCK_VEHICLE_TICK
    for tick in (whole, v):
        assert m.decode(m.encode(tick)) == tick and check(tick, run_limits(_SCENARIO)) is None
    assert rm.expand(whole.manifest, 30) == t.manifest and rm.expand(v.manifest, 30) == rm.vehicle_manifest(t.manifest)
    waits = {}
    for rid in (3, 4):
        node = nodes.build("robot", _SCENARIO, 0, rid, None)
        waits[rid] = dict(Inbox(node, _SCENARIO, FakeBus())._walk(v.manifest, None))
    assert waits[3][keys.POSE.format(robot_id=3)] == 1 and keys.POSE.format(robot_id=4) not in waits[4]


# a per-robot type's count for each of 30 ids (0: none): one count for most, others for a few
_PER_ROBOT = st.builds(
    lambda base, other: {r: other.get(r, base) for r in range(30)},
    st.integers(0, 3),
    st.dictionaries(st.integers(0, 29), st.integers(0, 3), max_size=20),
)


@given(fixes=_PER_ROBOT, truths=_PER_ROBOT, states=_PER_ROBOT, recs=_RECORDS, subs=_SUBS, area=_AREA)
@settings(max_examples=500, deadline=None)
def test_a_compacted_manifest_is_the_same_manifest_to_every_node(fixes, truths, states, recs, subs, area):
    """:func:`fleet.wire.runtime.compact` of any manifest of a 30-robot run (per-robot types
    with any share of the ids, other records beside them) is never longer, :func:`expand`
    gives the manifest back, and a node with any subscriptions and area waits for the same
    in it as in the manifest (the walk reads EVERY records, the counts below them, and drops
    what sums to nothing)."""
    from fleet.runtime.inbox import Inbox

    per = [(m.PoseFix.TYPE, r, -1, c) for r, c in fixes.items() if c]
    per += [(m.Truth.TYPE, r, -1, c) for r, c in truths.items() if c]
    per += [(m.SimState.TYPE, r, 5 if r % 5 else 6, c) for r, c in states.items() if c]  # most in one cell
    manifest = rm.merge([tuple(per), tuple(recs)])
    short = rm.compact(manifest, 30)
    assert len(short) <= len(manifest) and rm.expand(short, 30) == manifest
    fix = [rec for rec in manifest if rec[0] == m.PoseFix.TYPE]
    if len(fix) == 30 and len({(cell, c) for _, _, cell, c in fix}) == 1:  # one count for every id: one record
        assert [rec for rec in short if rec[0] == m.PoseFix.TYPE] == [(m.PoseFix.TYPE, rm.EVERY, *fix[0][2:])]
    node = EchoNode(0)
    node.subscriptions = tuple(subs)
    inbox = Inbox(node, _SCENARIO, FakeBus())
    assert inbox._walk(short, area) == inbox._walk(manifest, area) == _wanted_by_rule(inbox, manifest, area)


_CHUNKS = ("a", "b", "*", "**")


def _topics(max_len):
    import itertools

    return ["/".join(t) for n in range(1, max_len + 1) for t in itertools.product("abc", repeat=n)]


_ALL_TOPICS = _topics(6)


@given(
    a=st.lists(st.sampled_from(_CHUNKS), min_size=1, max_size=3).map("/".join),
    b=st.lists(st.sampled_from(_CHUNKS), min_size=1, max_size=3).map("/".join),
)
@settings(max_examples=300, deadline=None)
def test_two_patterns_intersect_exactly_when_a_topic_matches_both(a, b):
    """:func:`fleet.wire.keys.intersect` against the search over every topic of up to 6 chunks
    of ``a``, ``b`` and ``c`` (a witness needs no more chunks than the two patterns have
    that are not ``**``, and no other names)."""
    witness = any(keys.matches(a, t) and keys.matches(b, t) for t in _ALL_TOPICS)
    assert keys.intersect(a, b) == keys.intersect(b, a) == witness
