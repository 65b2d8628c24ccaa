"""The compiled wire (fleet/wire/_wire.c) against the Python it stands in for: the same
signatures, the same verdicts on signatures, the same messages from the same bytes, and the
same run end to end either way."""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import subprocess
import sys
import tracemalloc

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from procs import Sample

from fleet import plugins
from fleet.runtime import transport as tr
from fleet.wire import fast, limits
from fleet.wire import messages as m
from fleet.wire import runtime as rt

plugins.load()
W = fast.wire
needs_wire = pytest.mark.skipif(W is None, reason="FLEET_WIRE=python or the extension is not built")


def test_the_install_built_the_compiled_wire():
    """The README's install builds it (a C compiler is there); ``FLEET_WIRE=python`` opts out."""
    if fast.choice() != "python":
        assert W is not None
        assert tr.sign is W.sign and tr.verified is W.verify


def _plain_fixed(cls):
    return m.layout_of(cls)[1] is None and not hasattr(cls, "__post_init__") and "__slots__" not in cls.__dict__


FIXED = [cls for cls in m.registered_types() if _plain_fixed(cls)]


@needs_wire
def test_every_fixed_length_type_has_its_compiled_decoder_and_no_other_does():
    for cls in m.registered_types():
        assert (m._CODECS[cls].fast is not None) == (cls in FIXED), cls.__name__
    for cls in (m.SimState, m.Truth, m.Telemetry, m.PoseFix, m.TargetState):  # every tick's traffic
        assert cls in FIXED


def _python_decode(cls, data):
    """The Python codec alone; None where it refuses."""
    try:
        return m._CODECS[cls].decode_py(data)
    except m.DecodeError:
        return None


# ----------------------------------------------------------------------------- signatures

KEY = b"fleet/ch4-flock-30-0123abcd/robot/7/sim/0_-1"


@needs_wire
@settings(max_examples=300, deadline=None)
@given(
    secret=st.binary(max_size=64),
    key=st.binary(max_size=200),
    stamp=st.binary(max_size=24),
    payload=st.binary(max_size=600),
)
def test_signatures_are_keyed_blake2b_as_hashlib_computes_it(secret, key, stamp, payload):
    assert W.sign(secret, key, payload, stamp) == tr.sign_py(secret, key, payload, stamp)


@needs_wire
@pytest.mark.parametrize("total", [1, 2, 127, 128, 129, 255, 256, 257, 384, 385])
def test_signatures_at_every_block_boundary(total):
    """BLAKE2b's 128-byte blocks: the last one is compressed with its flag, a full buffer only
    once more data comes; the key block comes first."""
    for secret in (b"", b"k", bytes(range(64))):
        stamp = b"\x05" * 8
        payload = bytes(i % 251 for i in range(max(0, total - len(KEY) - 1 - len(stamp))))
        key = KEY[: max(0, total - 1 - len(stamp) - len(payload))]
        assert W.sign(secret, key, payload, stamp) == tr.sign_py(secret, key, payload, stamp)


@needs_wire
def test_a_secret_longer_than_blake2b_takes_is_refused_as_hashlib_refuses_it():
    for fn in (lambda s: W.sign(s, KEY, b"p", b"s"), lambda s: W.verify(s, KEY, b"p", bytes(24))):
        with pytest.raises(ValueError):
            fn(bytes(65))
    with pytest.raises(ValueError):
        tr.sign_py(bytes(65), KEY, b"p", b"s")


@needs_wire
@settings(max_examples=300, deadline=None)
@given(
    secret=st.binary(min_size=1, max_size=64),
    payload=st.binary(max_size=300),
    stamp=st.binary(max_size=12),
    tamper=st.sampled_from(["none", "tag", "stamp", "payload", "garbage"]),
    garbage=st.binary(max_size=40),
)
def test_verify_agrees_with_the_python_check_on_good_tampered_and_garbage_attachments(secret, payload, stamp, tamper, garbage):
    att = stamp + tr.sign_py(secret, KEY, payload, stamp)
    if tamper == "tag":
        att = att[:-1] + bytes([att[-1] ^ 1])
    elif tamper == "stamp" and stamp:
        att = bytes([att[0] ^ 0x80]) + att[1:]
    elif tamper == "payload":
        payload = payload + b"\0"
    elif tamper == "garbage":
        att = garbage
    got = W.verify(secret, KEY, payload, att)
    assert got == tr.verified_py(secret, KEY, payload, att)
    assert (got is not None) == (tamper == "none" or (tamper == "stamp" and not stamp))
    if got is not None:
        assert got == stamp


# ----------------------------------------------------------------------------- decoding


def _payloads(cls):
    """Bytes near a valid payload: random fields behind the right header (most decode), the
    same with a field made non-finite, a wrong version or type byte, a byte too few or too many."""
    codec = m._CODECS[cls]
    size = codec.fast.size
    fields = [c for c in codec.head.format[3:]]  # after "<BB"
    offsets, off = [], 2
    for c in fields:
        offsets.append((c, off))
        off += 1 if c == "?" else 8
    body = st.binary(min_size=size - 2, max_size=size - 2).map(lambda b: bytes([m.VERSION, cls.TYPE]) + b)
    floats_at = [o for c, o in offsets if c == "d"]

    def non_finite(data, pick, bad):
        if not floats_at:
            return data
        o = floats_at[pick % len(floats_at)]
        return data[:o] + struct.pack("<d", bad) + data[o + 8 :]

    def header(data, i, v):
        return data[:i] + bytes([v]) + data[i + 1 :]

    return st.one_of(
        body,
        st.builds(non_finite, body, st.integers(0, 63), st.sampled_from([float("nan"), float("inf"), -float("inf")])),
        st.builds(header, body, st.integers(0, 1), st.integers(0, 255)),
        body.map(lambda b: b[:-1]),
        st.builds(lambda b, x: b + x, body, st.binary(min_size=1, max_size=3)),
        st.binary(max_size=size + 2),
    )


@needs_wire
@pytest.mark.parametrize("cls", FIXED, ids=lambda c: c.__name__)
def test_the_compiled_decoder_accepts_exactly_what_the_python_codec_accepts(cls):
    @settings(max_examples=250, deadline=None)
    @given(_payloads(cls))
    def check(data):
        c = m._CODECS[cls].fast(data)
        p = _python_decode(cls, data)
        assert (c is None) == (p is None)
        if c is not None:
            assert type(c) is cls and c == p and hash(c) == hash(p)
            assert [type(v) for v in vars(c).values()] == [type(v) for v in vars(p).values()]
            assert m.encode(c) == m.encode(p)  # the same bits (0.0 and -0.0 told apart)
            assert m.decode(data, cls) == p  # the codec's own path, compiled first

    check()


@needs_wire
def test_a_compiled_message_is_a_frozen_dataclass_like_any_other():
    msg = m.SimState(3, 10, 0.5, 1.0, -2.0, 0.25, 0.4, 0.0, 1.5, -2.5)
    got = m._CODECS[m.SimState].fast(m.encode(msg))
    assert got == msg and repr(got) == repr(msg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.x = 0.0
    assert dataclasses.replace(got, x=9.0).x == 9.0
    assert m.topic_of(got) == m.topic_of(msg)


@needs_wire
def test_the_compiled_decoder_takes_only_bytes_and_leaks_nothing():
    dec = m._CODECS[m.Truth].fast
    data = m.encode(m.Truth(1, 2, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    assert dec(bytearray(data)) is None and dec(memoryview(data)) is None and dec("x" * len(data)) is None
    assert dec(data) is not None
    for _ in range(1000):  # warm
        dec(data)
        dec(data[:-1])
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(20000):
        dec(data)
        dec(data[:-1])
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert after - before < 10_000  # bytes; a leaked message a call would be ~2 MB


_I64 = st.integers(-(2**63), 2**63 - 1)
_RECORD = st.tuples(st.one_of(st.integers(-3, 300), _I64), st.integers(-3, 40), st.one_of(st.just(-1), _I64), st.integers(0, 9))


@needs_wire
@settings(max_examples=300, deadline=None)
@given(st.lists(_RECORD, max_size=60), st.integers(0, 3))
def test_manifest_records_decode_as_struct_does_and_repeat_as_the_same_tuples(records, repeats):
    """``records(buf)`` is ``tuple(struct.iter_unpack("<qqqq", buf))``, and a record it has
    seen before comes back as the very tuple it gave then (a manifest's records repeat)."""
    buf = b"".join(struct.pack("<qqqq", *r) for r in records)
    first = W.records(buf)
    assert first == tuple(struct.iter_unpack("<qqqq", buf)) and all(type(r) is tuple for r in first)
    for _ in range(repeats):
        again = W.records(buf)
        assert again == first and all(a is b for a, b in zip(again, first))


@needs_wire
def test_manifest_records_survive_the_table_emptying_and_refuse_a_partial_record():
    """More distinct records than the table keeps: every one still decodes right (the table
    empties itself when half full, mid-manifest too); a buffer not of whole records is refused."""
    records = [(1, i, i * 7919, 1) for i in range(10_000)]
    buf = b"".join(struct.pack("<qqqq", *r) for r in records)
    for _ in range(3):
        assert W.records(buf) == tuple(records)
    with pytest.raises(ValueError):
        W.records(buf[:-1])
    assert W.records(b"") == ()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(200):
        W.records(buf)
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert after - before < 2_000_000  # bytes; the table holds at most 2,048 records, ~0.3 MB


LIM = limits.RunLimits(robots=10, ticks=200, nodes=frozenset({-1, 0, 1, *range(2, 12)}))
_EDGE = st.sampled_from([-(2**63), -2, -1, 0, 1, 9, 10, 11, limits.MAX_CELL_ID, limits.MAX_CELL_ID + 1, limits.MAX_COUNT])
_ID = st.one_of(st.integers(-3, 300), _EDGE)


@needs_wire
@settings(max_examples=500, deadline=None)
@given(st.lists(st.tuples(st.one_of(st.sampled_from([c.TYPE for c in m.registered_types()]), _ID), _ID, _ID, _ID), max_size=8))
def test_the_compiled_record_check_is_record_ok(records):
    """The manifest records' compiled check (``records_ok``) says what ``_record_ok`` says of
    them all: any type id, robot or node id, cell and count, at and beyond every bound."""
    got = W.records_ok(tuple(records), limits._kinds_table(), LIM.robots, LIM.nodes, limits.MAX_CELL_ID, limits.MAX_COUNT)
    assert got is all(limits._record_ok(LIM, r) for r in records)


@needs_wire
def test_the_compiled_record_check_leaves_what_it_cannot_read_to_python():
    """Records that are not 4-tuples of 64-bit ints: ``None``, and check() still refuses or
    accepts them as the Python path does."""
    ok = (m.SimState.TYPE, 7, -1, 1)
    args = (limits._kinds_table(), LIM.robots, LIM.nodes, limits.MAX_CELL_ID, limits.MAX_COUNT)
    for odd in [
        (m.SimState.TYPE, 2**64, -1, 1),
        [m.SimState.TYPE, 7, -1, 1],
        (m.SimState.TYPE, 7, -1),
        (m.SimState.TYPE, True, -1, 1),
    ]:
        assert W.records_ok((ok, odd), *args) is None
    assert "manifest record" in limits.check(rt.Tick(1, False, 0.0, 1.0, (ok, (m.SimState.TYPE, 2**64, -1, 1))), LIM)
    assert limits.check(rt.Tick(1, False, 0.0, 1.0, (ok, (m.SimState.TYPE, True, -1, 1))), LIM) is None  # True == 1


@needs_wire
def test_a_decoder_refuses_a_layout_it_cannot_read():
    for args in [
        (m.Truth, ("a",), "dd", 5, 1),  # a code per name
        (m.Truth, ("a",), "f", 5, 1),  # f32 is not on the wire
        (m.Truth, (1,), "d", 5, 1),  # names are str
        (m.Truth, ("a",), "d", 256, 1),  # version and type are bytes
    ]:
        with pytest.raises((ValueError, TypeError)):
            W.Decoder(*args)


# ----------------------------------------------------------------------------- a sample's whole path


_FLOATS = st.one_of(
    st.floats(-100, 100),
    st.sampled_from([0.0, -0.0, 8.0, -8.0, 7.999999999999999, -1e-300, 1e308, -1e308, 262136.0, -262144.0]),
)
_INTS = st.one_of(st.integers(-3, 130), st.sampled_from([600, 601, 602, 1 << 40, -(1 << 63)]))
_VALUE = {float: _FLOATS, int: _INTS, bool: st.booleans()}


@st.composite
def _samples(draw):
    """A sample of an every-tick type as a run's process sends it, or one thing about it
    wrong: the sender or the cell not the key's, a stamp outside the run, missing or the
    wrong length, a signature that does not match, a robot id or tick outside the run."""
    cls = draw(st.sampled_from(FIXED))
    hints = {f.name: f.type for f in dataclasses.fields(cls)}
    msg = cls(**{n: draw(_VALUE[eval(t) if isinstance(t, str) else t]) for n, t in hints.items()})
    cell_m = draw(st.sampled_from([8.0, 0.0, 0.5]))
    secret = draw(st.sampled_from([None, b"k" * 16]))
    limits = draw(st.sampled_from([None, tr.RunLimits(100, 600, frozenset({0, 1, 2, 1 << 20}))]))
    bus = tr.Bus(None, "run1", cell_m, limits, secret)
    topic, cell = m.topic_of(msg), bus.cell_of(msg)
    wrong = draw(st.sampled_from(["none", "none", "sender", "cell", "stamp", "no stamp", "stamp bytes", "tag", "kind"]))
    if wrong == "sender" and "robot_id" in hints:
        topic = m.topic_of(dataclasses.replace(msg, robot_id=msg.robot_id + 1))
    if wrong == "cell":
        cell = (0, 0) if cell is None else (cell[0] + 1, cell[1])
    k = draw(st.one_of(st.integers(-2, 602), st.sampled_from([1 << 40])))
    stamp = b"" if wrong == "no stamp" else tr.stamp(k)[: 7 if wrong == "stamp bytes" else 8]
    key_expr = tr.keys.data_key("run1", topic, cell)
    payload = m.encode(msg)
    att = stamp if secret is None else stamp + tr.sign_py(secret, key_expr.encode(), payload, stamp)
    if wrong == "tag" and secret is not None:
        att = att[:-1] + bytes([att[-1] ^ 1])
    kind = tr.zenoh.SampleKind.DELETE if wrong == "kind" else tr._PUT
    return bus, Sample(key_expr, payload, att or None, kind)


@needs_wire
@settings(max_examples=600, deadline=None)
@given(_samples())
def test_a_compiled_route_gives_what_the_python_path_gives_or_leaves_the_sample_to_it(sample):
    """``Bus._take`` runs a sample through its key's compiled route and, where the route says
    None, through ``Bus._accept``: so the route must accept only what ``_accept`` accepts,
    give the same, and count it the same; and it must take every stamped sample that
    ``_accept`` takes (else it saves nothing)."""
    bus, smp = sample
    try:
        route = bus._route(smp.key_expr)[4]
    except (KeyError, ValueError):  # a key _accept drops before any route
        return
    expected = bus._accept(smp)
    counted = bus.received.copy()
    att = smp.attachment.to_bytes() if smp.attachment is not None else b""
    got = route(smp.payload.to_bytes(), att) if route is not None and smp.kind == tr._PUT else None
    if got is not None:
        assert got == expected and type(got) is tr.Received and type(got.msg) is type(expected.msg)
        assert m.encode(got.msg) == m.encode(expected.msg)
        counted[got.topic] += 1
        assert bus.received == counted
    elif expected is not None and expected.stamp is not None:
        pytest.fail(f"the route refused what _accept takes: {expected}")


@needs_wire
def test_every_tick_s_traffic_has_a_compiled_route():
    """Simulator states in their cells, truth, telemetry, camera fixes, the target: every
    one a robot or the launcher hears each tick goes through one C call."""
    lim = tr.RunLimits(10, 100, frozenset({0}))
    bus = tr.Bus(None, "run1", 8.0, lim, b"k" * 16)
    for msg in (
        m.SimState(3, 1, 0.05, 1.0, 2.0, 0.1, 0.5, 0.0, 9.0, -1.0),
        m.Truth(3, 1, 0.05, 1.0, 2.0, 0.1, 0.5, 0.0),
        m.TargetState(1, 0.05, 0.0, 0.0, 0.0, 0.5, 0.0),
    ):
        assert bus._route(tr.keys.data_key("run1", m.topic_of(msg), bus.cell_of(msg)))[4] is not None
    for cls in (m.Telemetry, m.PoseFix):
        assert bus._route(tr.keys.data_key("run1", cls.TOPIC.format(robot_id=3)))[4] is not None
    assert bus._route(tr.keys.data_key("run1", "clock/tick"))[4] is None  # a manifest: the Python path


def _signed_sim(**bus_args):
    """A bus of a signed run, a simulator state's key on it, the key's compiled route, and a
    signed sample's payload and attachment (stamped tick 5)."""
    bus = tr.Bus(None, "run1", 8.0, tr.RunLimits(10, 100, frozenset({0})), b"k" * 16, **bus_args)
    msg = m.SimState(3, 1, 0.05, 1.0, 2.0, 0.1, 0.5, 0.0, 9.0, -1.0)
    key_expr = tr.keys.data_key("run1", m.topic_of(msg), bus.cell_of(msg))
    payload, stamp = m.encode(msg), tr.stamp(5)
    att = stamp + tr.sign_py(b"k" * 16, key_expr.encode(), payload, stamp)
    return bus, msg, key_expr, bus._route(key_expr)[4], payload, att


@needs_wire
def test_a_route_notes_its_key_for_declaring_on_the_first_sample_it_accepts_only():
    """A bus declares a data key to Zenoh once it has accepted a sample on it (a signed one),
    whichever path took it: a refused sample notes nothing; a route notes its key once; a
    bus told not to declare keys (a realtime node's) notes none."""
    bus, msg, key_expr, route, payload, att = _signed_sim()
    assert route(payload, att[:-1] + b"\0") is None and route(payload, att[:8]) is None  # forged, unsigned
    assert bus._declared == {} and bus._to_declare == []
    assert route(payload, att) is not None
    assert bus._declared == {key_expr: None} and bus._to_declare == [key_expr]
    bus._declared.clear()
    bus._to_declare.clear()
    assert route(payload, att) is not None and bus._declared == {}  # once per route
    assert bus._accept(Sample(key_expr, payload, att, tr._PUT)) is not None  # the Python path notes it too
    assert bus._to_declare == [key_expr]
    assert bus._accept(Sample(key_expr, payload, att, tr._PUT)) is not None and bus._to_declare == [key_expr]
    quiet, _, _, route, _, _ = _signed_sim(declare_keys=False)  # a realtime node's
    assert route(payload, att) is not None and quiet._accept(Sample(key_expr, payload, att, tr._PUT))
    assert quiet._declared == {} and quiet._to_declare == []


def test_a_topic_names_the_id_its_messages_carry():
    assert tr._topic_id("robot/{robot_id}/sim", "robot/12/sim") == 12
    assert tr._topic_id("robot/{robot_id}/sim", "robot/-1/sim") == -1  # the run's limits refuse it
    assert tr._topic_id("target/state", "target/state") is None
    for topic in ("robot/012/sim", "robot/-0/sim", "robot/1x/sim", "robot//sim", "robot/1/sim/x", "target/state"):
        assert tr._topic_id("robot/{robot_id}/sim", topic) is False, topic
    assert tr._topic_id("target/state", "target/other") is False
    assert tr._topic_id("a/{robot_id}/{robot_id}", "a/1/1") is False  # not a template this reads


@needs_wire
def test_a_route_takes_only_bytes_and_leaks_nothing():
    bus, msg, key_expr, route, payload, att = _signed_sim()
    assert route(payload, att) == (m.topic_of(msg), msg, 5, (1, -1))
    assert route(bytearray(payload), att) is None and route(payload, memoryview(att)) is None and route("x", att) is None
    for _ in range(1000):
        route(payload, att)
        route(payload[:-1], att)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(20000):
        route(payload, att)
        route(payload, att[:-1])
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert after - before < 10_000
    assert bus.received[m.topic_of(msg)] == 1 + 1000 + 20000


@settings(max_examples=60, deadline=None)
@given(st.lists(_samples(), min_size=1, max_size=12))
def test_a_direct_bus_takes_from_its_queue_what_a_fifo_bus_takes_from_its_channels(samples):
    """The same samples, in a vehicle's data queue or in a FIFO channel: the same received
    items in the same order, the same counts, the same drops (compiled wire or not)."""

    class Fifo:  # a FIFO channel's try_recv
        def __init__(self, items):
            self.items = list(items)

        def try_recv(self):
            return self.items.pop(0) if self.items else None

    proto = samples[0][0]
    smps = [smp for _, smp in samples]
    make = lambda direct: tr.Bus(None, "run1", proto.cell_m, proto.limits, proto.secret, direct=direct)  # noqa: E731
    fifo, direct = make(False), make(True)
    fifo._fifos.append(Fifo(smps))
    for smp in smps:
        direct._data.put(smp)
    assert direct.poll(0.0) == fifo.poll(0.0)
    assert direct.received == fifo.received and direct.malformed_by_cause == fifo.malformed_by_cause
    one: list = []  # the one sample a wait for data wakes with, taken alone
    direct._take_one(smps[0], one)
    ref = fifo._accept(smps[0])
    assert one == ([] if ref is None else [ref])


# ----------------------------------------------------------------------------- a run either way


@pytest.mark.slow
@needs_wire
def test_a_run_over_zenoh_is_the_same_with_the_python_wire(tmp_path):
    """Five robot processes in lockstep with loss and latency injected, signed samples: the
    compiled and the Python per-sample path give the same trajectory and drop nothing."""
    out = {}
    for choice in ("c", "python"):
        summary = tmp_path / f"{choice}.json"
        r = subprocess.run(
            [sys.executable, "-m", "fleet.cli", "run", "ch4-flock-30", "--robots", "5", "--duration-s", "4", "--loss", "0.2",
             "--latency-ms", "50", "--no-record", "--out", str(tmp_path / choice), "--summary-json", str(summary)],
            capture_output=True, text=True, timeout=300, env={**os.environ, fast.ENV: choice},
        )  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        out[choice] = json.loads(summary.read_text())
    assert out["c"]["trajectory_sha256"] == out["python"]["trajectory_sha256"]
    assert out["c"]["malformed_dropped"] == out["python"]["malformed_dropped"] == 0
