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

from fleet import plugins
from fleet.runtime import transport as tr
from fleet.wire import fast
from fleet.wire import messages as m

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
