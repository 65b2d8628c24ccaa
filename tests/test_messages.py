"""Codec: round trips for every message type, malformed payloads rejected, topics checked."""

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.wire import messages as m

F = st.floats(allow_nan=False, allow_infinity=False, width=64)
INT = st.integers(-(2**62), 2**62)
RID = st.integers(0, 10**6)


def _strategy(cls):
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    args = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if f.name == "robot_id":
            args[f.name] = RID
        elif tp is float:
            args[f.name] = F
        elif tp is int:
            args[f.name] = INT
        elif tp is bool:
            args[f.name] = st.booleans()
        else:
            (rec,) = [a for a in typing.get_args(tp) if a is not Ellipsis]
            parts = [F if t is float else INT for t in typing.get_args(rec)]
            args[f.name] = st.lists(st.tuples(*parts), max_size=20).map(tuple)
    return st.builds(cls, **args)


ALL = [m.SimState, m.Truth, m.Telemetry, m.TargetState, m.PoseFix, m.RadioStats, m.Impair]


@pytest.mark.parametrize("cls", ALL)
def test_round_trip(cls):
    @settings(max_examples=80, deadline=None)
    @given(_strategy(cls))
    def check(msg):
        data = m.encode(msg)
        assert m.decode(data) == msg
        assert m.decode(data, cls) == msg
        assert m.check_sender(m.topic_of(msg), msg)

    check()


@pytest.mark.parametrize("cls", ALL)
def test_truncated_and_extended_payloads_are_rejected(cls):
    @settings(max_examples=30, deadline=None)
    @given(_strategy(cls))
    def check(msg):
        data = m.encode(msg)
        for bad in (data[:-1], data + b"\x00", data[:1], b""):
            with pytest.raises(m.DecodeError):
                m.decode(bad, cls)

    check()


def test_wrong_version_type_and_non_finite_values():
    msg = m.Truth(1, 2, 0.1, 1.0, 2.0, 0.3, 0.4, 0.5)
    data = bytearray(m.encode(msg))
    with pytest.raises(m.DecodeError):
        m.decode(bytes([99]) + bytes(data[1:]))
    with pytest.raises(m.DecodeError):
        m.decode(bytes(data), m.SimState)
    nan = bytes(data[: 2 + 8 + 8]) + struct.pack("<d", math.nan) + bytes(data[2 + 24 :])
    with pytest.raises(m.DecodeError):
        m.decode(nan)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash(data):
    try:
        m.decode(data)
    except m.DecodeError:
        pass


def test_sender_must_match_the_key():
    msg = m.SimState(3, 1, 0.1, 0, 0, 0, 0, 0, 0, 0)
    assert m.check_sender("robot/3/sim", msg)
    assert not m.check_sender("robot/4/sim", msg)
    assert not m.check_sender("robot/3/truth", msg)
    assert not m.check_sender("nonsense", msg)


def test_type_ids_are_unique():
    with pytest.raises(TypeError):

        @m.register
        class Clash:  # noqa: F811
            TYPE = 1
            TOPIC = "x"
