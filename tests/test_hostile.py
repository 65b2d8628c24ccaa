"""Nothing on the wire can crash a process: total decoding (fleet.wire.limits) under
property tests, rate-limited drop logs, and a hostile client that learns every key of a
live run and floods it with random, truncated, bit-flipped, NaN, oversized, empty and
replayed payloads, in both clocks."""

from __future__ import annotations

import dataclasses
import math
import random
import struct
import threading
import time
import typing
from collections import deque

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st
from procs import client_of, inproc_sha
from test_runtime_process import launched

from fleet import plugins
from fleet.runtime import transport as tr
from fleet.wire import limits
from fleet.wire import messages as m
from fleet.wire import runtime as rt

plugins.load()
LIM = limits.RunLimits(robots=10, ticks=200, nodes=frozenset({-1, 0, 1, *range(2, 12)}))
TYPES = m.registered_types()


def _value(tp: typing.Any, rnd: random.Random) -> typing.Any:
    if tp is float:
        return rnd.choice([0.0, -1.0, 1e300, rnd.uniform(-1e3, 1e3)])
    if tp is int:
        return rnd.choice([-1, 0, 1, 3, 9, 10, 200, 201, -(2**63), 2**63 - 1, rnd.randint(-5, 300)])
    if tp is bool:
        return rnd.random() < 0.5
    (rec,) = [a for a in typing.get_args(tp) if a is not Ellipsis]
    return tuple(tuple(_value(t, rnd) for t in typing.get_args(rec)) for _ in range(rnd.randint(0, 4)))


def _instance(cls: type, rnd: random.Random) -> typing.Any:
    hints = typing.get_type_hints(cls)
    return cls(**{f.name: _value(hints[f.name], rnd) for f in dataclasses.fields(cls)})


@settings(max_examples=400, deadline=None)
@given(st.integers(0, len(TYPES) - 1), st.integers(0, 2**32), st.lists(st.integers(0, 10**6), max_size=6), st.integers(-3, 8))
def test_any_mutation_of_any_message_decodes_or_is_refused_never_raises(ti, seed, flips, cut):
    """Every registered type, random field values (ids and ticks in and out of the run), then
    bit flips and truncation or extension: decode raises only DecodeError, and check() of
    whatever decodes returns a reason or None."""
    rnd = random.Random(seed)
    msg = _instance(TYPES[ti], rnd)
    data = bytearray(m.encode(msg))
    for f in flips:
        data[f % len(data)] ^= 1 << (f % 8)
    data = data[: max(0, len(data) + cut)] if cut < 0 else data + bytes(cut)
    try:
        got = m.decode(bytes(data))
    except m.DecodeError:
        return
    why = limits.check(got, LIM)
    assert why is None or isinstance(why, str)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(-5, 300), st.integers(-3, 20), st.integers(-3, 2**33), st.integers(-3, 2**25)), max_size=8))
def test_a_manifest_names_only_real_types_robots_and_cells(records):
    """A tick whose manifest passes check() can be planned by a node without error."""
    tick = rt.Tick(5, False, 0.0, 1.0, tuple(records))
    if limits.check(tick, LIM) is None:
        for t, r, _, _ in tick.manifest:
            rt.manifest_topic(t, r)  # would raise KeyError for an unknown type


def test_out_of_run_ids_and_ticks_are_refused():
    assert "robot id" in limits.check(m.Truth(10, 1, 0.0, 0, 0, 0, 0, 0), LIM)
    assert "tick" in limits.check(m.Truth(3, 500, 0.0, 0, 0, 0, 0, 0), LIM)
    assert limits.check(m.Truth(3, 200, 0.0, 0, 0, 0, 0, 0), LIM) is None
    assert "node id" in limits.check(rt.Done(99, 1, False, ()), LIM)
    assert "manifest record" in limits.check(rt.Tick(1, False, 0.0, 1.0, ((250, -1, -1, 1),)), LIM)
    assert "manifest record" in limits.check(rt.Tick(1, False, 0.0, 1.0, ((m.SimState.TYPE, 77, -1, 1),)), LIM)
    assert "robot id" in limits.check(m.PoseFix(42, 1, 0.0, 0.0, 0, 0, 0, 0, 0, 1), LIM)
    # EVERY (a published tick's record for every robot) only for a type with a topic per robot
    every, fewer = (m.PoseFix.TYPE, rt.EVERY, -1, 1), (m.PoseFix.TYPE, 3, -1, -1)
    assert limits.check(rt.Tick(1, False, 0.0, 1.0, (every, fewer)), LIM) is None
    for bad in [(m.TargetState.TYPE, rt.EVERY, -1, 1), (rt.Done.TYPE, rt.EVERY, -1, 1), (m.PoseFix.TYPE, -3, -1, 1)]:
        assert "manifest record" in limits.check(rt.Tick(1, False, 0.0, 1.0, (bad,)), LIM)
    assert "manifest record" in limits.check(rt.Tick(1, False, 0.0, 1.0, ((*fewer[:3], -limits.MAX_COUNT - 1),)), LIM)
    # a node that waits for every robot's fixes spreads each EVERY record over the fleet: bounded
    many = tuple((m.SimState.TYPE, rt.EVERY, cell, 1) for cell in range(limits.MAX_EVERY + 1))
    assert limits.check(rt.Tick(1, False, 0.0, 1.0, many[:-1]), LIM) is None
    assert "EVERY manifest records" in limits.check(rt.Tick(1, False, 0.0, 1.0, many), LIM)
    assert "EVERY manifest records" in limits.check(rt.Tick(2, False, 0.0, 1.0, many), LIM)  # the good records cached


def test_the_cache_of_good_manifest_records_is_per_run():
    """A record found good in one run is not taken as good in a smaller one, and a bad record
    beside cached good ones is still refused."""
    rec = (m.SimState.TYPE, 7, -1, 1)
    assert limits.check(rt.Tick(1, False, 0.0, 1.0, (rec,)), LIM) is None
    small = limits.RunLimits(robots=5, ticks=200, nodes=LIM.nodes)
    assert "manifest record" in limits.check(rt.Tick(1, False, 0.0, 1.0, (rec,)), small)
    assert "manifest record" in limits.check(rt.Tick(2, False, 0.0, 1.0, (rec, (250, -1, -1, 1))), LIM)


def test_a_decoded_manifest_is_shared_but_each_tick_is_its_own():
    a, b = (m.decode(m.encode(rt.Tick(k, False, 0.0, 1.0, ((m.SimState.TYPE, 3, -1, 2),)))) for k in (4, 5))
    assert (a.tick, b.tick) == (4, 5) and a.manifest is b.manifest  # one tuple: the receivers' caches hit
    assert a == rt.Tick(4, False, 0.0, 1.0, ((m.SimState.TYPE, 3, -1, 2),))


def test_drop_logs_are_rate_limited(caplog):
    now = [0.0]
    th = tr.Throttle(clock=lambda: now[0])
    with caplog.at_level("WARNING", logger="fleet.runtime.transport"):
        for i in range(10_000):
            now[0] = i * 0.01  # 100 s of drops at 100 per second
            th.note("undecodable" if i % 2 else "foreign key", "fleet/x/y", str(i))
    assert len(caplog.records) <= 2 * tr.FIRST_SHOWN + 100 / tr.SUMMARY_EVERY_S + 1


# ----------------------------------------------------------------------------- a hostile client, live

MUTATIONS = ("random", "truncated", "flipped", "nan", "oversized", "empty", "replayed")
NAN = struct.pack("<d", math.nan)


def _mutate(kind: str, data: bytes, rnd: random.Random) -> bytes:
    if kind == "random":
        return bytes(rnd.getrandbits(8) for _ in range(rnd.randint(1, 200)))
    if kind == "truncated":
        return data[: rnd.randint(0, max(0, len(data) - 1))]
    if kind == "flipped":
        b = bytearray(data or b"\0")
        for _ in range(rnd.randint(1, 4)):
            i = rnd.randrange(len(b))
            b[i] ^= 1 << rnd.randrange(8)
        return bytes(b)
    if kind == "nan":
        if len(data) < 11:
            return NAN
        i = rnd.randrange(2, len(data) - 8)
        return data[:i] + NAN + data[i + 8 :]
    if kind == "oversized":
        return data + bytes(rnd.choice([1, 1000, limits.MAX_PAYLOAD + 1]))
    if kind == "empty":
        return b""
    return data  # replayed as it was


class Hostile:
    """Subscribes to every key of the run and republishes mutated copies of what it hears on
    the same keys, and garbage on keys it makes up, until stopped (bounded: ``limit`` puts)."""

    def __init__(self, conf: zenoh.Config, run: str, limit: int = 20_000, listen: str = "fleet/**"):
        self.conf, self.run, self.limit, self.listen = conf, run, limit, listen
        self.seen: deque[tuple[str, bytes, bytes | None]] = deque(maxlen=500)
        self.sent = {k: 0 for k in MUTATIONS}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        rnd = random.Random(7)
        with tr.open_session(self.conf) as session:

            def hear(sample: zenoh.Sample) -> None:
                att = sample.attachment
                self.seen.append((str(sample.key_expr), sample.payload.to_bytes(), att.to_bytes() if att is not None else None))

            sub = session.declare_subscriber(self.listen, hear)
            n = 0
            while not self.stop.is_set() and n < self.limit:
                if not self.seen:
                    time.sleep(0.01)
                    continue
                key, data, att = rnd.choice(list(self.seen))
                kind = MUTATIONS[n % len(MUTATIONS)]
                if n % 50 == 0:  # a key it makes up, in the run's space
                    key = f"fleet/{self.run}/robot/{rnd.randint(-3, 99999)}/{rnd.choice(['sim/0_0', 'truth', 'telemetry', 'x'])}"
                if rnd.random() < 0.3:
                    att = rnd.choice([None, b"", b"\xff" * 8, tr.stamp(rnd.randint(-(10**9), 10**9))])
                session.put(key, _mutate(kind, data, rnd), attachment=att)
                self.sent[kind] += 1
                n += 1
                time.sleep(0.0005)
            sub.undeclare()

    def __enter__(self) -> "Hostile":
        self.thread.start()
        return self

    def __exit__(self, *exc: typing.Any) -> None:
        self.stop.set()
        self.thread.join(30)


@pytest.mark.slow
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_hostile_client_crashes_nothing(tmp_path, clock):
    """Access control off (an authenticated client may put on any key): the decoders face it all."""
    with launched(tmp_path, "--robots", "4", "--duration-s", "8", "--clock", clock, "--no-record", "--no-access-control") as run:
        info = run.info()
        pids = run.child_pids()
        with Hostile(client_of(run.dir), info["run"]) as h:
            rc = run.wait(300)
        assert rc == 0, run.err()[-3000:]
        summ = run.summary()
    assert all(v > 0 for v in h.sent.values()), h.sent
    assert summ["crashed_nodes"] == "" and summ["robots_crashed"] == 0
    assert summ["ticks_completed"] == round(8 / 0.05)
    assert summ["malformed_dropped"] > 0 and summ["malformed_by_cause"]
    nodes_json = (run.dir / "nodes.json").read_text()
    assert '"dropped_by_cause"' in nodes_json and '"crashed": true' not in nodes_json
    assert set(pids) >= {"target", "positioning", "robot/0"}
    if clock == "lockstep":  # signed samples: only exact copies get through, and they change nothing
        assert summ["trajectory_sha256"] == inproc_sha(4, 8.0)
        assert "unsigned" in summ["malformed_by_cause"]


@pytest.mark.slow
def test_a_hostile_robot_changes_nothing_under_access_control(tmp_path):
    """Access control on, the hostile client holding robot 0's credential: the router refuses
    its puts on every other key, robot 0's own keys get only unsigned garbage (dropped) and
    exact replays; the lockstep trajectory is the one without it. (It listens on the run's
    keys: the router does not let it subscribe to ``fleet/**``.)"""
    with launched(tmp_path, "--robots", "4", "--duration-s", "8", "--no-record") as run:
        info = run.info()
        with Hostile(client_of(run.dir, "robot-0"), info["run"], listen=f"fleet/{info['run']}/**") as h:
            rc = run.wait(300)
        assert rc == 0, run.err()[-3000:]
        summ = run.summary()
    assert sum(h.sent.values()) > 100, h.sent
    assert summ["crashed_nodes"] == "" and summ["ticks_completed"] == round(8 / 0.05)
    assert summ["trajectory_sha256"] == inproc_sha(4, 8.0)
    causes = summ["malformed_by_cause"]
    assert "unsigned" in causes  # its own keys: through the router, refused by the signature
    assert "foreign key" not in causes and "no message type for this topic" not in causes  # made-up keys: refused by the router
