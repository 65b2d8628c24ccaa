"""One fleet run split across machines: the router side and the connecting side.

**Router side** (``python launch.py SCENARIO --listen tcp/<its address>:7447 --robot-ids 0-9``):
the launcher (:mod:`fleet.runtime.launcher`) runs the router, the clock, the collector, the target,
positioning, the recorder and the robots listed. The scenario's other robots are *remote*:
members of the lockstep barrier that it does not start. It waits for their liveliness tokens
(``--wait-s``, default :data:`REMOTE_WAIT_S`) and supervises them by liveliness alone: a
remote robot whose token vanishes before its final ``Done`` has crashed. Through
:func:`fleet.runtime.rundesc.serve` it answers queries on :data:`fleet.wire.keys.RUN_INFO`
with the run description and declares its own liveliness token (:data:`fleet.wire.keys.LAUNCHER`).

**Connecting side** (``python launch.py --connect tls/<router address>:7447 --join join.json
--robot-ids 10-19``): with the router side's ``join.json`` (its robots' credentials, the
router's CA: :mod:`fleet.runtime.auth`) :func:`connect_main` fetches the description (:func:`fleet.runtime.rundesc.fetch`, retried
for ``--wait-s``, default :data:`CONNECT_WAIT_S`), checks it (:func:`fleet.runtime.rundesc.parse`:
format, project version, message codec, scenario) and the robot ids, writes ``run.json`` and ``scenario.json`` into its own
run directory, starts its robot processes as clients of the remote router and supervises
them until they have all ended or the router side's launcher is gone.

The barrier and the manifests do not care where a node runs, so a split lockstep run has
the same ``trajectory_sha256`` as the run on one host and as :func:`fleet.runtime.inproc.run`.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import queue
import re
import time
from collections import Counter
from collections.abc import Iterable
from typing import Any

import zenoh

from fleet import nodes
from fleet.analysis import summary as report
from fleet.runtime import RunError, auth, transport
from fleet.runtime.children import Child, Signals, quiet_logging, say, spawn, spawn_method, stop_children
from fleet.runtime.rundesc import RunInfo, fetch, parse
from fleet.runtime.rundir import log_name, new_run_dir, write_run_json
from fleet.wire import keys

log = logging.getLogger("fleet.runtime.multihost")

REMOTE_WAIT_S = 300.0  # router side: how long to wait for the remote robots (--wait-s)
CONNECT_WAIT_S = 60.0  # connecting side: how long to wait for the router's answer (--wait-s)
REMOTE_GONE_S = 3.0  # router side: token gone this long without a final Done: crashed
LAUNCHER_SEEN_S = 15.0  # connecting side: the router side's launcher token must show up by then
_ENDPOINT = re.compile(r"[a-z][a-z0-9-]*/\S+:\d{1,5}([?#]\S*)?")


def id_ranges(ids: Iterable[int]) -> str:
    """``[0, 1, 2, 5, 7, 8]`` -> ``"0-2,5,7-8"`` (the ``--robot-ids`` syntax)."""
    out: list[str] = []
    xs = sorted(set(ids))
    i = 0
    while i < len(xs):
        j = i
        while j + 1 < len(xs) and xs[j + 1] == xs[j] + 1:
            j += 1
        out.append(str(xs[i]) if i == j else f"{xs[i]}-{xs[j]}")
        i = j + 1
    return ",".join(out)


def robots_text(ids: Iterable[int]) -> str:
    """``robot 3`` or ``robots 3-5,8``."""
    ids = sorted(set(ids))
    return f"robot{'s' if len(ids) != 1 else ''} {id_ranges(ids)}"


def check_ids(ids: list[int], robots: int | None = None, what: str = "the scenario") -> list[int]:
    """``--robot-ids`` as a sorted list; refuse an empty list, repeats, ids outside the fleet."""
    if not ids:
        raise RunError("--robot-ids selects no robot")
    twice = sorted(i for i, n in Counter(ids).items() if n > 1)
    if twice:
        raise RunError(f"--robot-ids names robot {id_ranges(twice)} more than once")
    if robots is not None:
        outside = [i for i in ids if not 0 <= i < robots]
        if outside:
            raise RunError(f"--robot-ids {id_ranges(outside)}: {what} has robots 0-{robots - 1}")
    return sorted(ids)


# ----------------------------------------------------------------------------- connecting side


_FROM_ROUTER = (
    ("robots", "--robots"),
    ("seed", "--seed"),
    ("duration_s", "--duration-s"),
    ("clock", "--clock"),
    ("rate", "--rate"),
    ("loss", "--loss"),
    ("burst_len", "--burst-len"),
    ("latency_ms", "--latency-ms"),
    ("jitter_ms", "--jitter-ms"),
    ("range_m", "--range-m"),
)


def check_connect_args(args: argparse.Namespace) -> str:
    """The endpoint of ``--connect``; a one-line usage error for what does not go with it."""
    if args.listen:
        raise RunError("--listen and --connect exclude each other (one side runs the router, the other connects to it)")
    if len(args.connect) > 1:
        raise RunError("give one --connect endpoint (the router side's)")
    endpoint = args.connect[0]
    if not _ENDPOINT.fullmatch(endpoint):
        raise RunError(f"--connect wants a Zenoh endpoint like tcp/192.168.1.10:7447, got '{endpoint}'")
    if args.robot_ids is None:
        raise RunError("--connect needs --robot-ids (the robots this side runs, e.g. 10-19)")
    if args.transport == "inproc":
        raise RunError("--transport inproc runs the whole fleet in one process; it cannot --connect")
    if args.scenario is not None:
        raise RunError(f"--connect takes the scenario from the router side: drop '{args.scenario}'")
    given = [flag for name, flag in _FROM_ROUTER if getattr(args, name, None) is not None]
    if given:
        raise RunError(f"--connect takes the scenario, seed, clock and radio from the router side: drop {', '.join(given)}")
    if args.viewer or args.rerun_url:
        raise RunError("the router side makes the recording: drop --viewer/--rerun-url on the connecting side")
    check_ids(args.robot_ids)
    if getattr(args, "tls_cert", None) or getattr(args, "tls_key", None) or getattr(args, "no_access_control", False):
        raise RunError("--tls-cert, --tls-key and --no-access-control are for the router side: drop them with --connect")
    return endpoint


def join_args(args: argparse.Namespace, endpoint: str) -> tuple[auth.Join | None, str | None]:
    """``--join`` and ``--tls-ca`` of the connecting side, read and checked: the join file and
    the router's CA certificate (PEM text); a one-line error if they are unreadable or a
    ``tls/`` endpoint has no CA to check the router against."""
    join = auth.read_join(args.join) if getattr(args, "join", None) is not None else None
    ca_file = auth.check_file(getattr(args, "tls_ca", None), "TLS CA certificate (--tls-ca)")
    ca_pem = ca_file.read_text() if ca_file is not None else join.ca_pem if join is not None else None
    if auth.is_tls(endpoint) and ca_pem is None:
        raise RunError(f"{endpoint} is a TLS endpoint: give --join FILE (the router side's join.json) or --tls-ca FILE")
    return join, ca_pem


def connect_main(args: argparse.Namespace) -> int:
    """``fleet run --connect ENDPOINT --robot-ids IDS``: run these robots of a remote run."""
    endpoint = check_connect_args(args)
    join, ca_pem = join_args(args, endpoint)
    quiet_logging()
    return Remote(args, endpoint, join, ca_pem).execute()


class Remote:
    """The connecting side of a split run; :meth:`execute` returns the exit code."""

    def __init__(self, args: argparse.Namespace, endpoint: str, join: auth.Join | None = None, ca_pem: str | None = None):
        self.args, self.endpoint = args, endpoint
        self.join, self.ca_pem = join, ca_pem
        self.cred = join.credentials[auth.REMOTE] if join is not None else None
        self.ids = sorted(args.robot_ids)  # checked by check_connect_args
        self.wait_s = args.wait_s if args.wait_s is not None else CONNECT_WAIT_S
        self.signals = Signals(lambda: self.children)
        self.router_gone = False
        self.children: list[Any] = []
        self.info: RunInfo | None = None
        self.t0 = time.monotonic()

    def execute(self) -> int:
        with self.signals.installed():
            say(f"asking {self.endpoint} for its run (up to {self.wait_s:g} s)")
            got = fetch(self.endpoint, self.wait_s, lambda: self.signals.interrupted, self.cred, self.ca_pem)
            if got is None:
                say("interrupted before connecting")
                return 0
            self.info = info = self.check(*got)
            self.setup(info)
            self.run(info)
        return self.summarise()

    def check(self, payload: bytes, alive: list[str]) -> RunInfo:
        info = parse(payload, self.endpoint)
        if info.started:
            raise RunError(
                f"run {info.run} at {self.endpoint} has already started; remote robots must connect before its first tick"
            )
        check_ids(self.ids, info.s.run.robots, f"run {info.run}")
        if self.join is not None and self.join.run != info.run:
            raise RunError(f"--join is for run {self.join.run}, but the router at {self.endpoint} runs {info.run}")
        theirs = [i for i in self.ids if i in info.router_ids]
        if theirs:
            waits = id_ranges(info.remote_ids) or "none"
            raise RunError(
                f"--robot-ids {id_ranges(theirs)}: the router side of run {info.run} runs these robots "
                f"itself (it waits for: {waits})"
            )
        taken = [i for i in self.ids if f"robot/{i}" in alive]
        if taken:
            raise RunError(f"{robots_text(taken)} already connected to run {info.run} from another host")
        return info

    # -------------------------------------------------------------- files and children

    def setup(self, info: RunInfo) -> None:

        self.run_dir = new_run_dir(info.s.name, self.args.out, "-remote")
        (self.run_dir / "scenario.json").write_text(json.dumps(info.scenario, indent=1) + "\n")
        vehicle = nodes.vehicle(info.s)  # the scenario's vehicle kind, not the first one registered
        for i in self.ids:
            nid = nodes.node_id(vehicle.name, i)
            name = nodes.node_name(nid)
            self.children.append(Child(vehicle.name, i, nid, name, self.run_dir / log_name(name), vehicle=True))
        self.by_name = {c.name: c for c in self.children}
        self.tls_ca = None
        if self.join is not None:  # each robot's credential (and the tools'), as on the router side
            users = [auth.user_of(c.name) for c in self.children] + [auth.TOOL]
            missing = [u for u in users[:-1] if u not in self.join.credentials]
            if missing:
                raise RunError(f"--join holds no credentials for {', '.join(missing)} (the router side does not wait for them)")
            auth.write_credentials(self.run_dir, [self.join.credentials[u] for u in users if u in self.join.credentials])
        if self.ca_pem is not None:
            self.tls_ca = auth.auth_dir(self.run_dir) / "ca.pem"
            self.tls_ca.write_text(self.ca_pem)
        self.write_run_json(router_open=False)

    def write_run_json(self, router_open: bool) -> None:
        info = self.info
        assert info is not None
        d = {
            "run": info.run,
            "endpoint": self.endpoint,
            "clock": info.clock,
            "rate": info.rate,
            "seed": info.seed,
            "scenario": info.s.name,
            "launcher_pid": os.getpid(),
            "viewer": False,
            "rerun_url": None,
            "children": {c.name: c.popen.pid for c in self.children if c.popen is not None},
            "router_open": router_open,
            "connecting_side": True,
            "robot_ids": self.ids,
            "router_robot_ids": list(info.router_ids),
            "secret": info.secret,
            "auth": self.join is not None,
            "tls_ca": str(self.tls_ca) if self.tls_ca is not None else None,
        }

        write_run_json(self.run_dir, d)

    def run(self, info: RunInfo) -> None:

        method = spawn_method()
        say(
            f"run {info.run}: {robots_text(self.ids)} of {info.s.run.robots} here, router {self.endpoint}, "
            f"{info.clock} clock, logs in {self.run_dir}"
        )
        try:
            for c in self.children:  # before this process opens any Zenoh session
                if self.signals.interrupted:
                    break
                spawn(c, self.run_dir, info.s, method)
            self.write_run_json(router_open=True)  # tools (fleet impair) may reach the run from here
            self.supervise(info, transport)
        finally:
            if self.signals.interrupted:  # stop them now
                say(f"stopping {robots_text(self.ids)}")
                stop_children(self.children, 0.0, quiet=True)
            else:  # they have ended, or the router side is gone (said so): give them a moment
                stop_children(self.children, quiet=self.router_gone)

    def supervise(self, info: RunInfo, transport: Any) -> None:
        """Until every robot process has exited, a signal came, or the launcher is gone."""

        try:
            session = transport.open_session(
                transport.client_config([self.endpoint], self.cred, ca_pem=self.ca_pem), timeout_s=10.0
            )
        except zenoh.ZError:
            say(f"error: the router at {self.endpoint} is gone")
            self.router_gone = True
            return
        events: queue.SimpleQueue[tuple[str, bool]] = queue.SimpleQueue()

        def on_token(sample: Any) -> None:
            events.put((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        with transport.closing(session):
            _sub = session.liveliness().declare_subscriber(
                keys.liveliness_pattern(info.run),  # noqa: F841
                zenoh.handlers.Callback(on_token),
                history=True,
            )
            t_open = time.monotonic()
            seen_launcher, all_up = False, False
            while not self.signals.interrupted:
                try:
                    key, alive = events.get(timeout=0.1)
                except queue.Empty:
                    key = None
                while key is not None:
                    try:
                        name = keys.node_from_liveliness(info.run, key)
                    except KeyError:
                        name = ""
                    if name == keys.LAUNCHER:
                        seen_launcher = seen_launcher or alive
                        self.router_gone = self.router_gone or not alive
                    elif name in self.by_name and alive:
                        self.by_name[name].ready = True
                    try:
                        key, alive = events.get_nowait()
                    except queue.Empty:
                        key = None
                for c in self.children:
                    rc = c.popen.poll() if c.popen is not None else None
                    if rc is not None and c.exit_code is None:
                        c.exit_code = rc
                        if rc != 0:
                            c.crashed = True
                            say(f"{c.name} died (exit code {rc}); see {c.log_path}")
                if not all_up and all(c.ready for c in self.children):
                    all_up = True
                    say(f"{robots_text(self.ids)} connected; the router side runs the clock")
                if all(c.popen is None or c.popen.poll() is not None for c in self.children):
                    return
                if not seen_launcher and time.monotonic() - t_open > LAUNCHER_SEEN_S:
                    self.router_gone = True
                if self.router_gone:
                    say(f"the router side's launcher at {self.endpoint} is gone; stopping {robots_text(self.ids)}")
                    return

    # -------------------------------------------------------------- the end

    def summarise(self) -> int:

        info = self.info
        assert info is not None
        rows, exit_codes = [], {}
        early = False
        for c in self.children:
            rc = c.exit_code
            exit_codes[c.name] = rc
            state = "finished" if rc == 0 else "crashed" if c.crashed else "not started" if c.popen is None else "stopped"
            early = early or (state == "stopped" and self.router_gone and not self.signals.interrupted)
            rows.append(f"  {c.name:<10} {state:<11} exit code {rc}")
        crashed = [c.name for c in self.children if c.crashed]
        summ = {
            "run": info.run,
            "router": self.endpoint,
            "scenario": info.s.name,
            "robots": info.s.run.robots,
            "robot_ids": id_ranges(self.ids),
            "robots_here": len(self.ids),
            "robots_finished": sum(1 for c in self.children if c.exit_code == 0),
            "robots_crashed": len(crashed),
            "crashed_nodes": ",".join(crashed),
            "exit_codes": exit_codes,
            "interrupted": self.signals.interrupted,
            "router_gone_early": early,
            "wall_s": time.monotonic() - self.t0,
            "run_dir": str(self.run_dir),
        }
        print(f"run {info.run}, connecting side: {robots_text(self.ids)} of {info.s.run.robots}, router {self.endpoint}")
        print("\n".join(rows))
        print(f"  crashed: {', '.join(crashed) or 'none'}")
        print("  the fleet's summary (trajectory_sha256, metrics) is printed on the router side")
        report.write_json(summ, self.run_dir / "summary.json")
        if self.args.summary_json:
            report.write_json(summ, self.args.summary_json)
        return 1 if early else 0
