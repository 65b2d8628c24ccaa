"""The wire's per-sample path, compiled: :mod:`fleet.wire._wire` (C, ``_wire.c``).

Every sample a process sends is signed, and every sample it receives is checked and decoded;
with a hundred processes on two cores that Python was a fifth of a robot's thread. The
extension does the same work on the same bytes: the keyed BLAKE2b signature of
:func:`fleet.runtime.transport.sign` and the decoding of every fixed-length message type of
:mod:`fleet.wire.messages` (those without a variable-length field: what robots exchange and
report every tick). It only ever accepts what the Python codec accepts; anything else (an
invalid payload, a manifest) goes to the Python codec, which decodes it or says why not.
``tests/test_fast_wire.py`` checks both against each other on arbitrary bytes, and
``tests/fuzz_decoders.py`` fuzzes the compiled decoders with the Python ones.

``FLEET_WIRE=python`` runs the Python path everywhere (``fleet bench scale --wire c,python``
runs both side by side), ``FLEET_WIRE=c`` makes a missing extension an error; by default
(``auto``) the extension is used when it was built (the install builds it where there is a C
compiler).
"""

from __future__ import annotations

import os
from types import ModuleType

ENV = "FLEET_WIRE"
CHOICES = ("auto", "c", "python")


def choice() -> str:
    """``FLEET_WIRE``'s value; ``ValueError`` for one not in :data:`CHOICES`."""
    value = os.environ.get(ENV, "auto")
    if value not in CHOICES:
        raise ValueError(f"{ENV}={value!r}: expected {', '.join(CHOICES)}")
    return value


def _load() -> ModuleType | None:
    try:
        wanted = choice()
    except ValueError:  # refused in one line by check(), which the command line runs first
        return None
    if wanted == "python":
        return None
    try:
        from fleet.wire import _wire
    except ImportError:
        return None
    return _wire


wire: ModuleType | None = _load()  # read once, at import: a forked process inherits the choice


def check() -> None:
    """Refuse a ``FLEET_WIRE`` that cannot be honoured (``ValueError``, one line)."""
    if choice() == "c" and wire is None:
        raise ValueError(f"{ENV}=c but the compiled wire is not built (reinstall with a C compiler)")
