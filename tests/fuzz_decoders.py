"""Coverage-guided fuzzing of everything a process does with bytes from the wire (atheris):
the codec of every registered message type, the run checks of fleet.wire.limits, the cell
names of keys, the key parser, the tick stamps and a data sample's whole accept path. Any
exception but the ones these functions document (DecodeError, ValueError, KeyError) is a
crash. The compiled decoders, signature check and accept routes (fleet/wire/_wire.c, where
built) run on the same bytes and must agree with the Python ones (a disagreement is a crash
too).

A short run is part of the tests (tests/test_fuzz.py); a long one:
``python tests/fuzz_decoders.py -max_total_time=3600``.
"""

from __future__ import annotations

import sys

import atheris

with atheris.instrument_imports(include=["fleet", "positioning", "target"]):  # not NumPy, SciPy, Zenoh (90 s)
    from fleet import plugins
    from fleet.runtime import transport
    from fleet.wire import cellid, fast, keys, limits
    from fleet.wire import messages as m

from procs import Sample  # noqa: E402 (after the instrumented imports: the fuzzer's targets are those)

plugins.load()
TYPES = m.registered_types()
LIM = limits.RunLimits(robots=30, ticks=1200, nodes=frozenset({-1, 0, 1, *range(2, 32)}))
RUN = "ch4-flock-30-0123abcd"


SECRET = bytes(range(32))
BUS = transport.Bus(None, RUN, 8.0, LIM, SECRET)  # receives on no session: _accept and _route only
ROUTED = [cls for cls in TYPES if m.compiled_decoder(cls) is not None]  # the types a compiled route takes


def python_decode(cls: type, payload: bytes) -> object:
    """The Python codec alone; None where it refuses."""
    try:
        return m._CODECS[cls].decode_py(payload)
    except m.DecodeError:
        return None


def one(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    what = fdp.ConsumeIntInRange(0, 5)
    if what == 0:  # a payload for a type the topic names, or whatever its header says
        expected = TYPES[fdp.ConsumeIntInRange(0, len(TYPES) - 1)] if fdp.ConsumeBool() else None
        payload = fdp.ConsumeBytes(fdp.remaining_bytes())
        cls = (
            expected
            if expected is not None
            else (m._BY_ID[payload[1]].cls if len(payload) > 1 and payload[1] in m._BY_ID else None)
        )
        compiled = m._CODECS[cls].fast if cls is not None else None
        if compiled is not None:  # the compiled decoder accepts exactly what Python accepts
            c, p = compiled(payload), python_decode(cls, payload)
            if (c is None) != (p is None) or (c is not None and m.encode(c) != m.encode(p)):
                raise AssertionError(f"compiled and Python decoders disagree on {payload!r}: {c!r} vs {p!r}")
        try:
            msg = m.decode(payload, expected)
        except m.DecodeError:
            return
        limits.check(msg, LIM)
        m.encode(msg)
    elif what == 4:  # a signed sample's attachment, right or wrong
        key, payload, att = fdp.ConsumeBytes(40), fdp.ConsumeBytes(100), fdp.ConsumeBytes(fdp.remaining_bytes())
        if len(att) % 2:  # half of them made valid
            att = att[:8] + transport.sign_py(SECRET, key, payload, att[:8])
        if fast.wire is not None and fast.wire.verify(SECRET, key, payload, att) != transport.verified_py(
            SECRET, key, payload, att
        ):
            raise AssertionError(f"compiled and Python signature checks disagree on {att!r}")
    elif what == 5:  # a data sample of the run, right or wrong: its compiled route agrees with _accept
        cls = ROUTED[fdp.ConsumeIntInRange(0, len(ROUTED) - 1)]
        codec = m._CODECS[cls]
        vals = [
            fdp.ConsumeIntInRange(-2, 1300)
            if c == "q"
            else fdp.ConsumeBool()
            if c == "?"
            else fdp.ConsumeFloatInRange(-50.0, 50.0)
            if fdp.ConsumeBool()
            else fdp.ConsumeRegularFloat()
            for c in codec.head.format[3:]
        ]
        msg = codec._make(tuple(vals))
        topic, cell = m.topic_of(msg), BUS.cell_of(msg)
        if "{" in cls.TOPIC and fdp.ConsumeBool():  # another sender's key
            topic = cls.TOPIC.format(robot_id=fdp.ConsumeIntInRange(-2, 40))
        if cell is not None and fdp.ConsumeBool():  # another cell's key
            cell = (cell[0] + fdp.ConsumeIntInRange(-1, 1), cell[1] + fdp.ConsumeIntInRange(-1, 1))
        key_expr = keys.data_key(RUN, topic, cell)
        try:
            route = BUS._route(key_expr)[4]
        except (KeyError, ValueError):
            return
        payload = m.encode(msg)
        if fdp.ConsumeBool():  # a byte changed
            i = fdp.ConsumeIntInRange(0, len(payload) - 1)
            payload = payload[:i] + bytes([fdp.ConsumeIntInRange(0, 255)]) + payload[i + 1 :]
        stamp = transport.stamp(fdp.ConsumeIntInRange(-3, 1300)) if fdp.ConsumeBool() else fdp.ConsumeBytes(10)
        att = stamp + transport.sign_py(SECRET, key_expr.encode(), payload, stamp) if fdp.ConsumeBool() else fdp.ConsumeBytes(30)
        expected = BUS._accept(Sample(key_expr, payload, att))
        got = route(payload, att) if route is not None else None
        if got is not None and (got != expected or m.encode(got.msg) != m.encode(expected.msg)):
            raise AssertionError(f"a compiled route and _accept disagree on {key_expr} {payload!r} {att!r}")
    elif what == 1:  # a key expression
        try:
            keys.split_key(RUN, fdp.ConsumeUnicodeNoSurrogates(200))
        except (KeyError, ValueError):
            pass
    elif what == 2:  # a cell chunk
        try:
            cellid.parse_chunk(fdp.ConsumeUnicodeNoSurrogates(40))
        except ValueError:
            pass
    else:  # a tick stamp or a request time in an attachment
        att = fdp.ConsumeBytes(fdp.remaining_bytes())
        for read in (transport.read_stamp, transport.read_request_at):
            try:
                read(att)
            except ValueError:
                pass


if __name__ == "__main__":
    atheris.Setup(sys.argv, one)
    atheris.Fuzz()
