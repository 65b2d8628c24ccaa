"""Pinned trajectories: a refactoring must leave every built-in robot scenario's run unchanged.

A pin is the true ``(x, y, theta)`` of every vehicle every :data:`EVERY_S` seconds of an
in-process lockstep run, compared within :data:`ATOL` (metres, radians). Not a hash of the
whole run: a lockstep run is bit-identical on one machine, but the last bits of a float
operation differ between CPUs (numpy and the C library pick SIMD code by what the CPU has),
and a hash pinned on one machine fails on another. Measured: one unit in the last place in
the L1 filter's discretisation moves ``testbed`` by at most 1.3e-10 m over its run and
``ch4-flock-30`` by 9.6e-10 m over 60 s, so ``ATOL`` = 1e-6 keeps a margin of 1000 while
any change of behaviour moves a vehicle by far more.

The pins in ``pins.json`` were made from the code whose trajectory hashes had been pinned
before the code was reorganised into layers (the hashes they replace held on the machine
that made them). ``python tests/pins.py`` compares the current code with them;
``python tests/pins.py --write`` re-makes them, for a change meant to alter behaviour.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

PINS = Path(__file__).with_name("pins.json")
EVERY_S = 10.0
ATOL = 1e-6

# key -> (scenario, overrides, seed): every built-in robot scenario, and the processes' runs
JOBS: dict[str, tuple[str, dict | None, int]] = {
    "ch4-flock-30/0": ("ch4-flock-30", None, 0),
    "ch4-flock-30/1": ("ch4-flock-30", None, 1),
    "ch4-hetero-30/0": ("ch4-hetero-30", {"run": {"duration_s": 20.0}}, 0),
    "ch4-ideal-30/0": ("ch4-ideal-30", None, 0),
    "ch4-naive-30/0": ("ch4-naive-30", None, 0),
    "ch4-naive-30/1": ("ch4-naive-30", None, 1),
    "ch4-turn-20/0": ("ch4-turn-20", None, 0),
    "testbed/0": ("testbed", None, 0),
    "testbed/1": ("testbed", None, 1),
    "ch4-flock-30/0/10-robots-20s-lossy": (
        "ch4-flock-30",
        {"run": {"robots": 10, "duration_s": 20.0}, "radio": {"loss": 0.2, "latency_ms": 50.0}},
        0,
    ),
}


def differences(key: str, samples: list) -> list[str]:
    """Where ``samples`` (``truth_samples`` of a run) leave the pin ``key``; empty if nowhere."""
    pinned = json.loads(PINS.read_text())
    if key not in pinned:
        return [f"{key}: no pin (python tests/pins.py --write)"]
    a, b = np.asarray(samples, dtype=float), np.asarray(pinned[key], dtype=float)
    if a.shape != b.shape:
        return [f"{key}: {a.shape} samples, pinned {b.shape}"]
    d = np.abs(a - b)
    d[..., 2] = np.abs((a[..., 2] - b[..., 2] + math.pi) % (2 * math.pi) - math.pi)  # angles: modulo 2 pi
    d = np.where(np.isnan(a) & np.isnan(b), 0.0, d)
    bad = np.argwhere(~(d <= ATOL))
    return [f"{key}: t = {k * EVERY_S:g} s, vehicle {i}, {'x y theta'.split()[c]} off by {d[k, i, c]:.3g}" for k, i, c in bad[:5]]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="re-make pins.json from the current code")
    args = p.parse_args(argv)
    from fleet.runtime import inproc

    keys = list(JOBS)
    runs = inproc.sweep([JOBS[k] for k in keys], sample_every_s=EVERY_S)
    got = {k: r["truth_samples"] for k, r in zip(keys, runs)}
    if args.write:
        PINS.write_text(json.dumps(got, separators=(",", ":")) + "\n")
        print(f"wrote {len(got)} pins to {PINS}")
        return 0
    bad = [line for k in keys for line in differences(k, got[k])]
    print("\n".join(bad) if bad else f"all {len(keys)} pins hold (within {ATOL:g})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
