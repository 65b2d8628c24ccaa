"""The Zenoh bus inside one test process: a router and a client on 127.0.0.1."""

from __future__ import annotations

import json
import time

import pytest
import zenoh

from fleet.runtime import transport as tr
from fleet.runtime.host import NODE_ZENOH_RUNTIME
from fleet.wire import keys
from fleet.wire import messages as m


@pytest.fixture(params=[False, True], ids=["fifo", "direct"])
def fabric(request):
    """A router and a client, each with a bus: data in FIFO channels (the launcher's) or
    handed over on Zenoh's thread to one queue (``direct``, a vehicle's)."""
    ep = tr.free_endpoint()
    assert ep.startswith("tcp/127.0.0.1:")
    with tr.open_session(tr.router_config([ep])) as router, tr.open_session(tr.client_config([ep])) as client:
        yield ep, tr.Bus(router, "t1", direct=request.param), tr.Bus(client, "t1", direct=request.param)


def _collect(bus, n, timeout_s=5.0):
    out: list = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out.extend(bus.poll(0.1))
    return out


def test_configs_listen_only_where_told():
    import json

    get = lambda c, k: json.loads(c.get_json(k))  # noqa: E731
    c = tr.router_config(["tcp/127.0.0.1:7000"])
    assert get(c, "listen/endpoints") == ["tcp/127.0.0.1:7000"]
    assert get(c, "scouting/multicast/enabled") is False and get(c, "scouting/gossip/enabled") is False
    assert get(c, "mode") == "router"
    c = tr.client_config(["tcp/127.0.0.1:7000"])
    assert get(c, "listen/endpoints") == [] and get(c, "mode") == "client"
    assert get(c, "connect/endpoints") == ["tcp/127.0.0.1:7000"]


def test_stamped_messages_arrive_decoded(fabric):
    _, router, client = fabric
    router.subscribe(keys.ROBOT_SIM)
    time.sleep(0.1)
    msg = m.SimState(3, 1, 0.05, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1)
    client.publish(msg, 7)
    (got,) = _collect(router, 1)
    assert got == tr.Received("robot/3/sim", msg, 7)
    assert router.received["robot/3/sim"] == 1 and client.published["robot/3/sim"] == 1


def test_malformed_samples_are_counted_and_dropped(fabric):
    _, router, client = fabric
    router.subscribe(keys.ROBOT_SIM)
    time.sleep(0.1)
    good = m.SimState(3, 1, 0.05, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1)
    client.put_raw("robot/3/sim", b"\x01\x01garbage")  # truncated
    client.put_raw("robot/3/sim", b"")  # empty
    client.put_raw("robot/2/sim", m.encode(good), tr.stamp(0))  # robot 3's state on robot 2's key
    client.put_raw("robot/3/sim", m.encode(m.Truth(3, 1, 0.05, 0, 0, 0, 0, 0)), tr.stamp(0))  # wrong type
    client.put_raw("robot/3/sim", m.encode(good), b"xyz")  # garbled stamp
    nan = m.encode(good)[:-8] + b"\x00\x00\x00\x00\x00\x00\xf8\x7f"  # emu_y = NaN
    client.put_raw("robot/3/sim", nan, tr.stamp(0))
    client.publish(good, 1)
    got = _collect(router, 1)
    time.sleep(0.2)
    got += router.poll(0.1)
    assert [g.msg for g in got] == [good]
    assert router.malformed == 6


def test_requests_carry_their_time(fabric):
    ep, router, _ = fabric
    router.accept_requests()
    time.sleep(0.1)
    tr.send_control(m.Impair(loss=0.3), connect=ep, run="t1", at_s=2.5)
    tr.send_control(m.Impair(range_m=5.0), connect=ep, run="t1")
    got = _collect(router, 2)
    assert got == [
        tr.Request("control/impair", m.Impair(loss=0.3), 2.5),
        tr.Request("control/impair", m.Impair(range_m=5.0), None),
    ]


def test_liveliness_presence(fabric):
    _, router, client = fabric
    router.watch_liveliness()
    token = client.alive("robot/4")
    (p,) = _collect(router, 1)
    assert p == tr.Presence("robot/4", True)
    token.undeclare()
    (p,) = _collect(router, 1)
    assert p == tr.Presence("robot/4", False)


def test_runs_do_not_hear_each_other(fabric):
    _, router, client = fabric
    other = tr.Bus(client.session, "t2")
    router.subscribe(keys.ROBOT_SIM)
    time.sleep(0.1)
    other.publish(m.SimState(3, 1, 0.05, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1), 0)
    time.sleep(0.3)
    assert router.poll(0.1) == [] and router.malformed == 0


def test_client_without_router_fails_fast():
    ep = tr.free_endpoint()
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError):
        tr.open_session(tr.client_config([ep]), timeout_s=0.3)
    assert time.monotonic() - t0 < 5.0


def test_cells_route_a_state_only_to_the_subscribers_of_its_cell(fabric):
    ep, router, client = fabric
    every = tr.Bus(router.session, "t1", cell_m=8.0)  # a recorder: every cell
    every.subscribe(keys.ROBOT_SIM)
    pub = tr.Bus(client.session, "t1", cell_m=8.0)
    with tr.open_session(tr.client_config([ep])) as s2:
        near = tr.Bus(s2, "t1", cell_m=8.0, direct=router.direct)  # a robot listening to cell (0, 0) only
        near.set_cells(keys.ROBOT_SIM, {(0, 0)}, counted=False)
        time.sleep(0.2)
        a = m.SimState(3, 1, 0.05, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1)  # cell (0, 0)
        b = m.SimState(4, 1, 0.05, 9.0, 2.0, 0.5, 1.0, 0.0, 9.5, -0.5)  # cell (1, -1)
        assert pub.publish(a, 1) == ("robot/3/sim", (0, 0))
        assert pub.publish(b, 1) == ("robot/4/sim", (1, -1))
        assert sorted((g.msg.robot_id, g.cell) for g in _collect(every, 2)) == [(3, (0, 0)), (4, (1, -1))]
        time.sleep(0.2)
        assert [(g.msg, g.cell) for g in near.poll(0.1)] == [(a, (0, 0))]
        # the area moves: one cell undeclared, one declared
        near.set_cells(keys.ROBOT_SIM, {(1, -1)})
        assert near.cell_changes == 2
        time.sleep(0.2)
        pub.publish(a, 2)
        pub.publish(b, 2)
        time.sleep(0.3)
        assert [g.msg for g in near.poll(0.1)] == [b]
        # a state under another cell's key, or under a garbled cell, is counted and dropped
        pub.put_raw("robot/3/sim/1_-1", m.encode(a), tr.stamp(3))
        pub.put_raw("robot/3/sim/1_x", m.encode(a), tr.stamp(3))
        pub.put_raw("robot/3/sim", m.encode(a), tr.stamp(3))  # no cell while cells are on
        time.sleep(0.3)
        assert near.poll(0.1) == [] and near.malformed == 1
        every.poll(0.1)
        assert every.malformed == 3
        assert set(every.malformed_by_cause) == {"cell does not match the key", "bad cell in the key"}


def test_a_bus_declares_the_keys_it_accepts_samples_on_and_no_others(fabric, monkeypatch):
    """Zenoh matches an undeclared key's every sample against every subscription, by its
    text; a bus declares each data key it has accepted a signed sample on, at the next poll
    (never one whose samples it refused: nobody outside the run makes it declare), at most
    DECLARED_KEYS_MAX of them, the oldest undeclared beyond; nothing is lost or reordered
    while keys come and go."""
    ep, router, _ = fabric
    monkeypatch.setattr(tr, "DECLARED_KEYS_MAX", 2)
    secret = b"k" * 32
    rx = tr.Bus(router.session, "t1", secret=secret, direct=router.direct)
    rx.subscribe(keys.ROBOT_SIM)
    with tr.open_session(tr.client_config([ep])) as cs:
        member, stranger = tr.Bus(cs, "t1", secret=secret), tr.Bus(cs, "t1")
        time.sleep(0.2)
        stranger.publish(m.SimState(5, 1, 0.05, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1), 1)  # unsigned
        sent, got = [], []
        for k in range(1, 6):
            for rid in (1, 2, 3):
                msg = m.SimState(rid, k, 0.05 * k, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1)
                member.publish(msg, k)
                sent.append(msg)
            got += [r.msg for r in _collect(rx, 3)]
            assert len(rx._declared) <= 3 and all(v is None or isinstance(v, zenoh.KeyExpr) for v in rx._declared.values())
        time.sleep(0.2)
        got += [r.msg for r in rx.poll(0.1)]
        assert sorted(got, key=lambda g: (g.robot_id, g.tick)) == sorted(sent, key=lambda g: (g.robot_id, g.tick))
        assert [g for g in got if g.robot_id == 1] == [g for g in sent if g.robot_id == 1]
        assert rx.malformed_by_cause == {"unsigned": 1}
        declared = {keys.key("t1", f"robot/{rid}/sim") for rid in (1, 2, 3)}
        assert set(rx._declared) <= declared and len([v for v in rx._declared.values() if v is not None]) == 2
        router.session.close()  # a closed session: the key stays undeclared, nothing raises
        rx._declared.clear()
        rx._declare(keys.key("t1", "robot/1/sim"))
        rx._declare_noted()
        assert rx._declared == {keys.key("t1", "robot/1/sim"): None}


def test_a_flood_cannot_keep_poll_from_returning(fabric, monkeypatch):
    """A subscriber fed faster than it decodes would be drained forever: poll() returns at
    most POLL_BUDGET items; what is left waits, in order, for the next calls."""

    class Endless:  # a channel that is never empty
        def __init__(self):
            self.n = 0

        def try_recv(self):
            self.n += 1
            return self.n

    monkeypatch.setattr(tr, "POLL_BUDGET", 50)
    _, router, client = fabric
    flood = tr.Bus(router.session, "t1")
    flood._fifos.append(Endless())
    monkeypatch.setattr(flood, "_accept", lambda sample: sample)
    assert flood.poll(0.0) == list(range(1, 51)) and flood.poll(0.0) == list(range(51, 101))

    router.subscribe(keys.ROBOT_SIM)  # the real channel: nothing lost or reordered across polls
    time.sleep(0.1)
    sent = [m.SimState(3, k, 0.05 * k, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1) for k in range(120)]
    for msg in sent:
        client.publish(msg)
    got, sizes = [], []
    deadline = time.monotonic() + 10.0
    while len(got) < len(sent) and time.monotonic() < deadline:
        batch = router.poll(0.1)
        sizes.append(len(batch))
        got.extend(batch)
    assert [r.msg for r in got] == sent and max(sizes) <= 50


class _Session:
    """Stands for a zenoh.Session whose close gives up (as Zenoh's does after its timeout)."""

    def __init__(self, fails: bool):
        self.fails, self.closed = fails, 0

    def close(self) -> None:
        self.closed += 1
        if self.fails:
            raise zenoh.ZError("close operation timed out!")


def test_data_ends_a_direct_bus_wait_for_data():
    """A vehicle waiting for a lockstep tick's last inputs wakes when one comes, not at the
    end of its wait (a minute here: the state comes after 0.2 s); a wait for the wake items
    only leaves the data where it is, in order, for the next look."""
    import threading

    ep = tr.free_endpoint()
    with tr.open_session(tr.router_config([ep])) as rs, tr.open_session(tr.client_config([ep])) as cs:
        node, client = tr.Bus(rs, "t1", direct=True), tr.Bus(cs, "t1")
        node.subscribe(keys.ROBOT_SIM)
        time.sleep(0.1)
        a, b = (m.SimState(3, k, 0.05 * k, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1) for k in (1, 2))
        later = threading.Timer(0.2, client.publish, (a, 1))
        later.start()
        t0 = time.monotonic()
        try:
            got = node.poll(60.0, data_wakes=True)
        finally:
            later.cancel()
        assert time.monotonic() - t0 < 30.0 and [r.msg for r in got] == [a]
        client.publish(b, 2)
        client.publish(a, 3)
        deadline = time.monotonic() + 10.0
        while node._data.qsize() < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert node.poll(0.05, wake_only=True) == []
        assert [(r.msg, r.stamp) for r in node.poll(0.0)] == [(b, 2), (a, 3)]


_KEEP_SCRIPT = """
import json, sys, threading, time
from fleet.runtime import transport as tr
from fleet.wire import keys
from fleet.wire.runtime import Tick
import zenoh
direct = sys.argv[1] == "direct"
local, seen, done = threading.local(), [], threading.Event()
def count(sample):
    local.n = getattr(local, "n", 0) + 1
    seen.append((threading.get_ident(), local.n))
    if len(seen) == 20:
        done.set()
ep = tr.free_endpoint()
with tr.open_session(tr.router_config([ep])) as rs, tr.open_session(tr.client_config([ep])) as cs:
    node, clock = tr.Bus(cs, "t1", direct=direct), tr.Bus(rs, "t1")
    node.subscribe(keys.CLOCK_TICK, wake=True)
    sub = cs.declare_subscriber("t1/probe", zenoh.handlers.Callback(count, indirect=False))
    time.sleep(0.2)
    for k in range(3):
        clock.publish(Tick(k, False, 0.0, 1.0, ()), k)
    ticks = []
    while len(ticks) < 3:
        ticks += node.poll(5.0)
    for _ in range(20):
        rs.put("t1/probe", b"x")
    assert done.wait(10)
print(json.dumps({"kept": len(tr._KEPT), "seen": seen}))
"""


@pytest.mark.parametrize("bus", ["fifo", "direct"])
def test_a_vehicles_bus_keeps_the_python_thread_state_of_zenohs_thread(bus):
    """zenoh-python takes the GIL on its own thread with ``PyGILState_Ensure``: without a thread
    state kept, each callback there runs in a new one (a thread-local value is gone at the
    next callback); once a direct bus's tick callback has run (:func:`keep_thread_state`), the
    state stays (the value counts on). In a fresh process with a node's Zenoh runtime."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, ZENOH_RUNTIME=NODE_ZENOH_RUNTIME)
    out = subprocess.run([sys.executable, "-c", _KEEP_SCRIPT, bus], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    counts = [n for _, n in got["seen"]]
    if bus == "fifo":  # its callbacks run on a Python thread: Zenoh's keeps no state
        assert got["kept"] == 0 and counts == [1] * 20
    else:
        assert got["kept"] == 1 and counts == list(range(1, 21))


def test_a_close_that_times_out_is_a_log_line_and_errors_inside_still_propagate(caplog):
    s = _Session(fails=True)
    with tr.closing(s) as got:
        assert got is s
    assert s.closed == 1
    assert [r.getMessage() for r in caplog.records] == ["closing the Zenoh session: close operation timed out!"]
    s = _Session(fails=True)
    with pytest.raises(KeyError):  # the error of the run, not the close's
        with tr.closing(s):
            raise KeyError("inside")
    assert s.closed == 1
    s = _Session(fails=False)
    with tr.closing(s):
        pass
    assert s.closed == 1


def test_realtime_nodes_let_the_fabric_drop_only_the_streams_between_nodes(fabric):
    """Under the realtime clock the message types marked LOSSY (what nodes hear from each
    other, replaced by the next one) go out with DROP: a receiver that cannot keep up loses
    them instead of holding up the router for every link. What the launcher collects and the
    runtime's own messages stay BLOCK, and lockstep (every sample counted) is BLOCK throughout."""
    from fleet import plugins
    from fleet.wire.runtime import Done

    plugins.load()
    lossy = {cls.__name__ for cls in m.registered_types() if getattr(cls, "LOSSY", False)}
    assert lossy == {"SimState", "TargetState", "PoseFix", "AgentState", "UAVState"}
    _, router, _ = fabric
    realtime, lockstep = tr.Bus(router.session, "t1", lossy=True), tr.Bus(router.session, "t1")
    router.subscribe(keys.ROBOT_SIM)
    time.sleep(0.1)
    msgs = [
        m.SimState(3, 1, 0.05, 1.0, 2.0, 0.5, 1.0, 0.0, 1.1, 2.1),
        m.TargetState(1, 0.05, 1.0, 2.0, 0.3, 0.4, 0.0),
        m.Truth(3, 1, 0.05, 1.0, 2.0, 0.5, 1.0, 0.0),
        Done(5, 1, False, ()),
    ]
    drop, block = zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK
    for msg in msgs:
        for bus, want in ((realtime, drop if getattr(msg, "LOSSY", False) else block), (lockstep, block)):
            bus.publish(msg, 1)
            ((pub, _),) = [v for (topic, _), v in bus._pubs.items() if topic == m.topic_of(msg)]
            assert pub.congestion_control == want, (type(msg).__name__, bus.lossy)
    got = _collect(router, 2)  # the state sent DROP arrives all the same on a fabric that keeps up
    assert [r.msg for r in got] == [msgs[0], msgs[0]]


def test_flush_says_whether_the_router_finished_the_query_behind_the_samples(fabric):
    _, router, client = fabric
    assert client.flush(timeout_s=5.0) is True  # no one answers here: the router says so at once
    held = []  # a queryable that never answers: the query ends at its timeout
    q = router.session.declare_queryable(keys.RUN_INFO, held.append)
    try:
        assert client.flush(timeout_s=0.5) is False
    finally:
        held.clear()
        q.undeclare()


def test_both_sides_of_a_link_announce_the_long_lease():
    """A link is closed only after ``LEASE_MS`` of silence, on the router and on the nodes."""
    assert tr.LEASE_MS >= 30_000
    for conf in (tr.router_config(["tcp/127.0.0.1:7447"]), tr.client_config(["tcp/127.0.0.1:7447"])):
        assert json.loads(conf.get_json("transport/link/tx/lease")) == tr.LEASE_MS


_READER = """
import json, os, sys, time
from fleet.runtime import transport as tr
conf = tr.client_config([sys.argv[1]])
if sys.argv[2] == "shm":
    conf.insert_json5("transport/shared_memory/enabled", "true")
got = []
with tr.open_session(conf) as s:
    sub = s.declare_subscriber("t/manifest", lambda x: got.append(x.payload.to_bytes().hex()))
    print("ready", flush=True)
    deadline = time.monotonic() + 20
    while len(got) < int(sys.argv[3]) and time.monotonic() < deadline:
        time.sleep(0.01)
    threads = sorted({open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")})
    print(json.dumps({"payloads": sorted(set(got)), "n": len(got), "threads": threads}), flush=True)
"""


@pytest.mark.parametrize("shm", [False, True], ids=["as-configured", "shared-memory-on"])
def test_large_samples_go_through_the_socket_not_shared_memory(shm):
    """A sample of 16 KB (a 100-robot tick's manifest) reaches another process whole, and
    that process starts no shared-memory watchdog thread (with Zenoh's default it does, and
    it wakes every 50 ms in every node: 3 % of the machine at 100 robots). The second case,
    shared memory switched back on at both ends, shows the check sees the thread."""
    import subprocess
    import sys

    ep, n, payload = tr.free_endpoint(), 40, bytes(range(256)) * 64
    conf = tr.router_config([ep])
    if shm:
        conf.insert_json5("transport/shared_memory/enabled", "true")
    with tr.open_session(conf) as router:
        reader = subprocess.Popen(
            [sys.executable, "-c", _READER, ep, "shm" if shm else "-", str(n)], stdout=subprocess.PIPE, text=True
        )
        try:
            assert reader.stdout.readline().strip() == "ready"
            pub = router.declare_publisher("t/manifest")
            deadline = time.monotonic() + 10
            while not pub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            for _ in range(n):  # spaced over ~1 s: 5 samples at once did not start the thread, even with shared memory on
                pub.put(payload)
                time.sleep(0.02)
            out = json.loads(reader.stdout.readline())
            assert reader.wait(timeout=30) == 0
        finally:
            if reader.poll() is None:
                reader.kill()
                reader.wait()
    assert out["n"] == n and out["payloads"] == [payload.hex()]
    assert any(t.startswith("Watchdog") for t in out["threads"]) is shm, out["threads"]
