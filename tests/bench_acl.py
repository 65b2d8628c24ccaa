"""The router's CPU per relayed sample with and without a run's access control (30 robots'
rules): ``python tests/bench_acl.py [SAMPLES] [PAIRS]``. A router in its own process relays
robot 0's 82-byte samples to one subscriber; its CPU time (not wall time: the machine may be
loaded) per sample is printed for each run, the two kinds alternating, then the medians."""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import zenoh

from fleet.runtime import auth
from fleet.runtime import transport as tr

RUN = "bench"


def speakers() -> list[auth.Speaker]:
    robots = [auth.node_speaker(f"robot/{i}", 2 + i, i) for i in range(30)]
    return robots + [auth.node_speaker("target", 0, None), auth.node_speaker("positioning", 1, None), auth.tool_speaker()]


def router(endpoint: str, run_dir: str, acl_on: bool) -> None:
    """Open the router, say so, and print its CPU seconds when stdin says stop."""
    acl = auth.acl(RUN, speakers()) if acl_on else None
    with tr.open_session(tr.router_config([endpoint], Path(run_dir, auth.AUTH_DIR, auth.DICTIONARY), acl), timeout_s=0.0):
        print("up", flush=True)
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        sys.stdin.readline()
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        print(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime, flush=True)


def one(run_dir: Path, creds: dict[str, auth.Credential], acl_on: bool, n: int) -> float:
    """Router CPU microseconds per sample of one run."""
    ep = tr.free_endpoint()
    cmd = [sys.executable, __file__, "--router", ep, str(run_dir), "1" if acl_on else "0"]
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None and p.stdin is not None and p.stdout.readline().strip() == "up"
        got, done = [0], threading.Event()

        def hear(sample: zenoh.Sample) -> None:
            got[0] += 1
            if got[0] >= n:
                done.set()

        with (
            tr.open_session(tr.client_config([ep], creds["robot-1"])) as listener,
            tr.open_session(tr.client_config([ep], creds["robot-0"])) as robot,
        ):
            sub = listener.declare_subscriber(tr.key(RUN, "robot/0/**"), hear)
            pub = robot.declare_publisher(tr.key(RUN, "robot/0/sim/0_0"), congestion_control=zenoh.CongestionControl.BLOCK)
            warm = threading.Event()
            while got[0] == 0 and not warm.wait(0.05):  # until the subscription has reached the router
                pub.put(b"w")
            got[0] = 0
            for _ in range(n):
                pub.put(b"x" * 82)
            done.wait(600)
            p.stdin.write("\n")
            p.stdin.flush()
            cpu = float(p.stdout.readline())
            sub.undeclare()
        return cpu / max(1, got[0]) * 1e6
    finally:
        p.kill()
        p.wait()


def main(argv: list[str]) -> None:
    if argv[:1] == ["--router"]:
        router(argv[1], argv[2], argv[3] == "1")
        return
    n = int(argv[0]) if argv else 20000
    pairs = int(argv[1]) if len(argv) > 1 else 3
    with tempfile.TemporaryDirectory() as d:
        creds = auth.new_credentials(sp.user for sp in speakers())
        auth.write_dictionary(Path(d), creds.values())
        res: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(pairs):
            for acl_on in (True, False):
                res[acl_on].append(one(Path(d), creds, acl_on, n))
                print(f"{'access control' if acl_on else 'open':<15} {res[acl_on][-1]:6.2f} us router CPU per sample", flush=True)
    on, off = statistics.median(res[True]), statistics.median(res[False])
    print(f"median: access control {on:.2f} us, open {off:.2f} us (+{on - off:.2f} us, x{on / off:.2f})")


if __name__ == "__main__":
    main(sys.argv[1:])
