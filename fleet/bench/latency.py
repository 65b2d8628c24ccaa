"""``fleet bench latency``: a simulator state's latency from publish to a neighbour's delivery,
against a raw zenoh-python ping between two processes, measured in the same run.

Two processes, clients of one router on ``tcp/127.0.0.1`` (Zenoh's runtimes on one worker
thread, as a node has them), ping-pong ``pings`` times in each of three ways, one after the
other in the same run; half the median round trip is the one-way latency:

* **raw**: zenoh-python alone, the way a ping is written: a publisher, a FIFO subscriber and
  a blocking ``recv()``, an 82-byte payload (a simulator state's size);
* **raw, polled**: the same, but the receiver looks at its channel the way a service waiting
  for data does (``try_recv`` every :data:`fleet.runtime.host.DATA_POLL_S` [0] seconds);
* **emulator**: the emulator's own path, :class:`fleet.runtime.transport.Bus` on both sides:
  a :class:`fleet.wire.messages.SimState` encoded, stamped, signed with the run's secret and
  published under its sender's cell; the neighbour subscribed to its listening area's cells,
  waiting as a lockstep vehicle waits for data (a direct bus: woken by the sample),
  checking the signature, decoding and checking the state against the run, then answering
  with its own state.

Injected latency is off (the radio model's delay is applied on top, in ticks, by design; a
state published in tick ``k`` is used in tick ``k + 1``). The ratio is emulator / raw.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from fleet.bench import footer, kill_all, machine, ratio, say, spread

MODES = ("raw", "raw_polled", "emulator")
PAYLOAD_BYTES = 82  # an encoded SimState
READY_TIMEOUT_S = 30.0
WARMUP = 20  # pings not counted (first samples set up routes)


def _peer(role: int, mode: str, endpoint: str, run: str, pings: int, out: Path, secret: bytes) -> None:
    """One side (forked): role 0 pings and writes the round trips, role 1 echoes."""
    from fleet.runtime import die_with_parent, host

    os.environ["ZENOH_RUNTIME"] = host.NODE_ZENOH_RUNTIME
    die_with_parent(os.getppid())
    import zenoh

    from fleet.runtime import transport
    from fleet.wire import keys

    total = pings + WARMUP
    rtts: list[float] = []
    with transport.closing(transport.open_session(transport.client_config([endpoint]), timeout_s=30.0)) as z:
        if mode == "emulator":
            from fleet.sim import cells
            from fleet.wire import messages as m
            from fleet.wire.limits import RunLimits

            cell_m = 8.0
            me = (0.0, 0.0) if role == 0 else (3.0, 0.0)  # neighbours 3 m apart, in one 8 m cell
            bus = transport.Bus(z, run, cell_m, RunLimits(2, total + 2, frozenset({2, 3})), secret, direct=True)
            bus.set_cells(keys.ROBOT_SIM, cells.area(*me, 8.0, 4.0, cell_m).cells, counted=False)
            poll = host.DATA_POLL_S[0]

            def send(k: int) -> None:
                bus.publish(m.SimState(role, k + 1, 0.05 * (k + 1), me[0], me[1], 0.1, 1.0, 0.1, me[0], me[1]), k)

            def wait() -> None:
                while True:
                    for got in bus.poll(poll, data_wakes=True):
                        if isinstance(got, transport.Received) and got.msg.robot_id != role:
                            return

        else:
            pub = z.declare_publisher(keys.key(run, f"bench/ping/{role}"), congestion_control=zenoh.CongestionControl.BLOCK)
            sub = z.declare_subscriber(keys.key(run, f"bench/ping/{1 - role}"), zenoh.handlers.FifoChannel(1024))
            payload = bytes(PAYLOAD_BYTES)
            poll = host.DATA_POLL_S[0]

            def send(k: int) -> None:
                pub.put(payload)

            if mode == "raw":

                def wait() -> None:
                    sub.recv().payload.to_bytes()

            else:

                def wait() -> None:
                    while (sample := sub.try_recv()) is None:
                        time.sleep(poll)
                    sample.payload.to_bytes()

        (out.parent / f"ready-{mode}-{role}").touch()
        while not (out.parent / f"ready-{mode}-{1 - role}").exists():
            time.sleep(0.01)
        time.sleep(0.2)  # the other side's subscriber is declared; let the router learn it
        for k in range(total):
            if role == 0:
                t0 = time.perf_counter()
                send(k)
                wait()
                if k >= WARMUP:
                    rtts.append(time.perf_counter() - t0)
            else:
                wait()
                send(k)
    if role == 0:
        out.write_text(json.dumps(rtts))


def run_pings(pings: int, tmp: Path) -> dict[str, list[float]]:
    """Every mode in turn (two forked peers each, this process the router); the round trips
    in seconds per mode. Runs in a fresh interpreter (it forks before opening any session)."""
    from fleet.runtime import transport

    endpoint = transport.free_endpoint()
    run = f"latency{os.getpid()}"
    secret = os.urandom(16)
    pids = []
    outs = {mode: tmp / f"rtt-{mode}.json" for mode in MODES}
    try:
        for mode in MODES:
            for role in (0, 1):
                pid = os.fork()
                if pid == 0:
                    code = 1
                    try:
                        _wait_turn(tmp, mode)
                        _peer(role, mode, endpoint, run, pings, outs[mode], secret)
                        code = 0
                    finally:
                        os._exit(code)
                pids.append(pid)
        with transport.closing(transport.open_session(transport.router_config([endpoint]))):
            for mode in MODES:
                (tmp / f"go-{mode}").touch()
                for pid in pids[:2]:
                    os.waitpid(pid, 0)
                pids = pids[2:]
    finally:
        kill_all(pids)
    return {mode: json.loads(outs[mode].read_text()) for mode in MODES}


def _wait_turn(tmp: Path, mode: str) -> None:
    deadline = time.monotonic() + 600.0
    while not (tmp / f"go-{mode}").exists():
        if time.monotonic() > deadline:
            raise RuntimeError("latency: never started")
        time.sleep(0.01)


def pings_once(pings: int, tmp: Path) -> dict[str, list[float]]:
    """:func:`run_pings` in a fresh interpreter (no fork after a Zenoh session was opened)."""
    from fleet.bench.runtime import node_env

    d = Path(tempfile.mkdtemp(dir=tmp))
    out = d / "result.json"
    cmd = [sys.executable, "-m", "fleet.bench.latency", str(pings), str(d), str(out)]
    proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True, env=node_env(), timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"latency run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(out.read_text())


def main(pings: int = 1000, repeats: int = 3) -> dict[str, Any]:
    """``repeats`` runs of every mode; per mode the one-way latency (half the median round
    trip of each run), median with min and max over the runs; the ratios."""
    at_start = machine()
    one_way: dict[str, list[float]] = {mode: [] for mode in MODES}
    p99: dict[str, list[float]] = {mode: [] for mode in MODES}
    with tempfile.TemporaryDirectory(prefix="bench-latency-") as d:
        for r in range(repeats):
            got = pings_once(pings, Path(d))
            for mode in MODES:
                xs = sorted(got[mode])
                one_way[mode].append(0.5 * statistics.median(xs) * 1e6)
                p99[mode].append(0.5 * xs[min(len(xs) - 1, int(0.99 * len(xs)))] * 1e6)
            say(f"  latency run {r + 1}: " + ", ".join(f"{mode} {one_way[mode][-1]:.0f} us" for mode in MODES))
    med = {mode: spread(one_way[mode]) for mode in MODES}
    return {
        "benchmark": "latency",
        "command": f"fleet bench latency --pings {pings} --repeats {repeats}",
        "params": {"pings": pings, "repeats": repeats, "payload_bytes": PAYLOAD_BYTES},
        "machine_at_start": at_start,
        "machine": machine(),
        "one_way_us": med,
        "p99_one_way_us": {mode: spread(p99[mode]) for mode in MODES},
        "ratio_emulator_over_raw": ratio(med["emulator"]["median"], med["raw"]["median"]),
        "ratio_emulator_over_raw_polled": ratio(med["emulator"]["median"], med["raw_polled"]["median"]),
    }


def render(report: dict[str, Any]) -> str:
    out = ["| path | one-way latency µs, median (min-max over runs) | p99 µs (median) |", "|---|---|---|"]
    for mode in MODES:
        x, p = report["one_way_us"][mode], report["p99_one_way_us"][mode]
        out.append(f"| {mode} | {x['median']:.0f} ({x['min']:.0f}-{x['max']:.0f}) | {p['median']:.0f} |")
    r1, r2 = report["ratio_emulator_over_raw"], report["ratio_emulator_over_raw_polled"]
    out.append(f"\nemulator / raw: {r1:.2f}; emulator / raw polled: {r2:.2f}")
    out.append(footer(report))
    return "\n".join(out)


if __name__ == "__main__":  # one run of every mode, in a fresh interpreter (see pings_once())
    _p, _tmp, _out = sys.argv[1:4]
    Path(_out).write_text(json.dumps(run_pings(int(_p), Path(_tmp))))
