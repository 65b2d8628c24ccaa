"""What a Zenoh router keeps per key expression: ``python tests/router_keys.py [N]``.

A router process (with one subscriber to ``run/x/**``) watches a client process declare a
publisher, put one sample and undeclare it, for N key expressions (default 4000), four times
over: the same key each time, N new keys, the same N keys again, the same key again. It prints
the router process's resident-set growth after each round. Measured (2 cores, eclipse-zenoh
1.x): +0.9 MB, +12.7 MB, +0.5 to 1.2 MB, +0.0 MB: about 3 KB for every key expression the router has
seen, kept after the publisher is gone; keys seen before cost nothing more. This is why a fleet
that keeps entering new spatial cells (a target driving off in a straight line) grows its
launcher (the router) and why ``fleet bench soak`` drives its target round a closed path.
Not a test: it measures memory, which the suite never asserts.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from fleet.runtime import transport as tr


def rss_mb() -> float:
    line = next(ln for ln in Path("/proc/self/status").read_text().splitlines() if ln.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024


def client(endpoint: str, mode: str, n: int) -> None:
    with tr.open_session(tr.client_config([endpoint])) as session:
        for i in range(n):
            pub = session.declare_publisher(f"run/x/robot/2/sim/c/{i if mode == 'new' else 0}/5")
            pub.put(b"x")
            pub.undeclare()
        time.sleep(0.5)


def main(n: int = 4000) -> None:
    endpoint = tr.free_endpoint()  # tcp/127.0.0.1:PORT
    with tr.open_session(tr.router_config([endpoint])), tr.open_session(tr.client_config([endpoint])) as sub:
        sub.declare_subscriber("run/x/**", lambda sample: None)
        time.sleep(0.3)
        rounds = (("same", "one key"), ("new", f"{n} new keys"), ("new", f"the same {n} keys again"), ("same", "one key"))
        for mode, keys in rounds:
            before = rss_mb()
            subprocess.run([sys.executable, __file__, "--client", endpoint, mode, str(n)], check=True)
            time.sleep(1.0)
            print(f"{n} publishers declared and undeclared on {keys}: router {rss_mb() - before:+.1f} MB", flush=True)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--client"]:
        client(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 4000)
