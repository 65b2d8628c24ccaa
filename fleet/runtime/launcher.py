"""The launcher: every node in its own OS process over Zenoh (``python launch.py [SCENARIO]``).

One launcher process is the fabric and the conductor of a run:

* it opens the run's Zenoh **router** on ``tcp/127.0.0.1:<free port>`` (or ``--listen``) and
  writes ``run.json`` and ``scenario.json`` into the run directory; the router admits only
  the run's processes, each with a password of its own, and lets each put only under its
  own keys (:mod:`fleet.runtime.auth`; ``auth/`` in the run directory, ``join.json`` for
  the connecting sides of a split run; TLS with a CA of the run's own for ``tls/`` endpoints);
* it starts one process per node (target, positioning, each robot, and the recorder unless
  ``--no-record``; :mod:`fleet.runtime.host`), each a client of the router, in its own process
  group, a little nicer than the launcher, logging to ``<run-dir>/<node>.log``; children
  die with it (parent-death signal). By default they are forked from the launcher *before*
  it opens any Zenoh session, with every module imported and the scenario validated, so a
  node is up in a fraction of a second and shares those pages; ``FLEET_SPAWN=exec`` starts
  fresh ``python -m fleet.runtime.host`` interpreters instead (~2 s of CPU each, mostly imports);
* with ``--robot-ids`` it starts only those robots: the others are *remote*, run by a
  connecting side on another host (:mod:`fleet.runtime.multihost`), members of the barrier that it
  waits for (liveliness) and supervises by liveliness alone; it answers the connecting
  sides' queries for the run description;
* it runs the **clock** (:mod:`fleet.runtime.clock`, driven by :mod:`fleet.runtime.drivers`):
  the lockstep barrier, or the realtime epoch;
* it **supervises** (:mod:`fleet.runtime.supervisor`): a node whose liveliness token vanishes or
  whose process exits before the end is dropped from the barrier and reported; the others carry on;
* it **collects** (:mod:`fleet.runtime.collector`) truth, telemetry, target and radio statistics
  into a :class:`fleet.analysis.record.Record` (waiting, at the end, until the nodes' totals say it
  has everything) and prints the summary; SIGINT/SIGTERM end the run early, still with a summary
  of the ticks completed, and exit 0;
* it forwards live control messages from tools (``fleet impair``) into the clock.

:class:`Launcher` itself sets the run up, writes its files, opens the router, orders the steps
of the run and hands what the bus delivers to those parts (:meth:`Launcher.pump`).
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import secrets
import sys
import time
from typing import Any

from fleet import nodes
from fleet import scenario as sc
from fleet.runtime import RunError, auth, multihost, rundesc, transport
from fleet.runtime.children import Child, Gate, process_age_s, quiet_logging, say, spawn, spawn_method, stop_children
from fleet.runtime.collector import Collector
from fleet.runtime.drivers import ClockDriver, publish_tick
from fleet.runtime.outcome import Outcome
from fleet.runtime.progress import Progress
from fleet.runtime.rundir import log_name, new_run_dir, write_run_json
from fleet.runtime.supervisor import Supervisor
from fleet.runtime.transport import Presence, Received, Request
from fleet.scenario import faults
from fleet.wire import keys
from fleet.wire.messages import FaultCommand, LinkImpair
from fleet.wire.runtime import Done, NodeReport, Tick

log = logging.getLogger("fleet.runtime.launcher")

CONTROL_PREFIX = "control/"  # the only topics tools may ask the launcher to publish on
RUN_ID_TOKEN_BYTES = 4  # a run id ends in this many random bytes (hex): runs of one scenario differ
SECRET_BYTES = 16  # the run's signing key: 128 bits, new for every run
RUN_ID_UNSAFE = "*$#?/ @"  # characters a run id (a Zenoh key segment, a file name) must not contain


class Launcher:
    """One run of a scenario over Zenoh; :meth:`execute` returns the exit code.

    Its parts: the children's :class:`~fleet.runtime.supervisor.Supervisor` (``sup``), the
    :class:`~fleet.runtime.collector.Collector` (``collector``), the run's
    :class:`~fleet.runtime.outcome.Outcome` (``out``) and, from tick 0, a
    :class:`~fleet.runtime.drivers.ClockDriver`. :func:`fleet.runtime.rundesc.serve` reads
    ``run_id``, ``s``, ``seed``, ``clock``, ``rate``, ``children``, ``remote_ids`` and
    ``t_first`` from it."""

    def __init__(self, s: Any, args: argparse.Namespace, extra_kinds: tuple[str, ...] = ()):
        """``extra_kinds``: node kinds started on request, one each (the recorder)."""
        self.s, self.args = s, args
        self.seed = s.run.seed
        self.clock = args.clock
        self.rate = float(args.rate)
        self.run_dir = new_run_dir(s.name, args.out)
        self.run_id = f"{(s.name or 'run').replace('/', '-')}-{secrets.token_hex(RUN_ID_TOKEN_BYTES)}"
        for ch in RUN_ID_UNSAFE:
            self.run_id = self.run_id.replace(ch, "-")
        self.endpoints = list(args.listen) or [transport.free_endpoint()]
        specs = nodes.fleet_specs(s)  # remote robots too: members of the barrier, started elsewhere
        robot_ids = getattr(args, "robot_ids", None)
        self.remote_ids = [] if robot_ids is None else sorted(set(range(s.run.robots)) - set(robot_ids))
        specs = specs + [(k, 0) for k in extra_kinds]
        self.children: list[Child] = []
        for kind_name, index in specs:
            k = nodes.kind(kind_name)
            nid = nodes.node_id(kind_name, index)
            name = nodes.node_name(nid)
            self.children.append(
                Child(
                    kind_name,
                    index,
                    nid,
                    name,
                    self.run_dir / log_name(name),
                    remote=k.vehicle and index in self.remote_ids,
                    vehicle=k.vehicle,
                    in_barrier=k.in_barrier,
                    process_faults=k.process_faults,
                    exit_timeout_s=k.exit_timeout_s,
                )
            )
        self.sup = Supervisor(self.children, self.remote_ids, getattr(args, "wait_s", None))
        self.out = Outcome(t_launch=time.monotonic(), age_at_launch=process_age_s())
        self.router_open = False  # tools (fleet impair) look for this in run.json
        self.secret = secrets.token_bytes(SECRET_BYTES)  # signs every sample of the run (transport.sign)
        self.requests: list[Any] = []  # control messages from tools, not yet given to the clock
        self.collector = Collector(s, self.clock, self.rate, self.run_dir, self.remote_ids, args.summary_json)
        self.progress = Progress(sys.stderr, s.run.duration_s)
        self.bus: transport.Bus | None = None  # once the router is open
        self.access_control = not getattr(args, "no_access_control", False)
        self.tls, self.dictionary, self.acl = self.secure()
        self.serving: list[Any] = []  # the run-description queryable (multi-host)

    @property
    def t_first(self) -> float | None:
        """Tick 0 (monotonic), None before it (the connecting sides ask: :mod:`fleet.runtime.multihost`)."""
        return self.out.t_first

    # -------------------------------------------------------------- who may speak

    def secure(self) -> tuple[auth.Tls | None, Any, dict[str, Any] | None]:
        """Credentials for every process (``auth/``), the router's dictionary, its access
        control (unless ``--no-access-control``), TLS for ``tls/`` endpoints and, in a split
        run, ``join.json`` (:mod:`fleet.runtime.auth`)."""
        tls = None
        cert, key, ca = tls_args(self.args)
        tls_endpoints = [e for e in self.endpoints if auth.is_tls(e)]
        if cert is not None:
            if not tls_endpoints:
                raise RunError("--tls-cert is for a tls/ endpoint: --listen tls/<address>:<port>")
            tls = auth.Tls(ca, cert, key)
        elif tls_endpoints:
            tls = auth.new_ca(self.run_dir, [auth.endpoint_host(e) for e in tls_endpoints])
        clear = [e for e in self.args.listen if not auth.is_tls(e) and not auth.endpoint_host(e).startswith("127.")]
        if clear:
            say(f"warning: {', '.join(clear)} is not TLS: this run travels in clear (listen on tls/<address>:<port>)")
        speakers = [auth.node_speaker(c.name, c.nid, c.index if c.vehicle else None) for c in self.children]
        speakers.append(auth.tool_speaker())
        if self.remote_ids:
            speakers.append(auth.remote_speaker())
        creds = auth.new_credentials(sp.user for sp in speakers)
        remote_users = {auth.user_of(c.name) for c in self.children if c.remote} | {auth.REMOTE}
        auth.write_credentials(self.run_dir, [c for u, c in creds.items() if u not in remote_users])
        dictionary = auth.write_dictionary(self.run_dir, creds.values())
        if self.remote_ids:
            auth.write_join(
                self.run_dir,
                self.run_id,
                self.endpoints,
                [c for u, c in creds.items() if u in remote_users | {auth.TOOL}],
                tls.ca if tls is not None else None,
            )
        return tls, dictionary, auth.acl(self.run_id, speakers) if self.access_control else None

    # -------------------------------------------------------------- files

    def write_files(self) -> None:
        (self.run_dir / "scenario.json").write_text(json.dumps(sc.to_dict(self.s), indent=1) + "\n")
        self.write_run_json()

    def write_run_json(self) -> None:
        info = {
            "run": self.run_id,
            "endpoint": self.endpoints[0],
            "clock": self.clock,
            "rate": self.rate,
            "seed": self.seed,
            "scenario": self.s.name,
            "launcher_pid": os.getpid(),
            "viewer": bool(self.args.viewer),
            "rerun_url": self.args.rerun_url,
            "children": {c.name: c.popen.pid for c in self.children if c.popen is not None},
            "router_open": self.router_open,
            "remote_robots": self.remote_ids,
            "secret": self.secret.hex(),
            "auth": True,
            "access_control": self.access_control,
            "tls_ca": str(self.tls.ca) if self.tls is not None and auth.is_tls(self.endpoints[0]) else None,
        }
        write_run_json(self.run_dir, info)

    # -------------------------------------------------------------- main

    def execute(self) -> int:

        self.write_files()
        say(
            f"run {self.run_id}: {len(self.children)} processes, router {self.endpoints[0]}, "
            f"{self.clock} clock, logs in {self.run_dir}"
        )
        method = spawn_method()
        signals = self.sup.signals
        gate = Gate()  # forked nodes connect once the router listens
        with signals.installed():
            try:
                # what the launcher holds now is the nodes' to share: frozen, their garbage
                # collections never write to it, so its pages are not copied into each of them
                gc.freeze()
                for c in self.children:  # before the router opens: no fork after zenoh.open
                    if signals.interrupted:
                        break
                    if not c.remote:
                        spawn(c, self.run_dir, self.s, method, gate=gate)
                gc.unfreeze()
                try:
                    router = transport.open_session(
                        transport.router_config(self.endpoints, self.dictionary, self.acl, self.tls), timeout_s=0.0
                    )
                except Exception as exc:  # zenoh.ZError: e.g. the --listen address is taken
                    raise RunError(
                        f"cannot open the Zenoh router on {', '.join(self.endpoints)}: {transport.error_text(exc)}"
                    ) from None
                finally:
                    gate.close()
                with transport.closing(router) as session:
                    self.bus = bus = transport.Bus(
                        session, self.run_id, self.s.radio.cell_m, transport.run_limits(self.s), self.secret
                    )
                    bus.subscribe(keys.CLOCK_DONE_ALL, wake=True)
                    for pat in self.collector.patterns:
                        bus.subscribe(pat)
                    bus.accept_requests()
                    bus.watch_liveliness()
                    self.router_open = True
                    self.write_run_json()
                    self.serving = rundesc.serve(session, self)  # the run description, for connecting sides
                    try:
                        if self.sup.wait_ready(self.pump, self.endpoints, self.out):
                            clocks = ClockDriver(
                                self.s,
                                self.rate,
                                bus,
                                self.pump,
                                self.requests,
                                self.sup,
                                self.progress,
                                self.out,
                                self.collector.truth_tick,
                                respawn=self.respawn,
                                pose_of=self.collector.pose_of,
                            )
                            clocks.lockstep() if self.clock == "lockstep" else clocks.realtime()
                        else:  # stopped or failed before tick 0: let the nodes that are up finish
                            publish_tick(bus, Tick(0, True, 0.0, self.rate, ()), self.s.run.robots)
                        self.collector.collect_rest(self.pump, self.sup, bus, self.out)
                        if self.clock == "realtime" and self.out.t_first is not None:
                            self.out.completed = self.collector.ran(self.sup)  # the final reports that came late count too
                    finally:
                        stop_children(self.children)
                        self.progress.close()
            finally:
                gate.close()  # (a fork that failed: the nodes forked before it may go and be stopped)
                stop_children(self.children, 0.0, quiet=True)  # only if the router never opened
            # still under the handlers: a signal while the summary is made is counted, not fatal
            return self.collector.summarise(self.sup, self.bus, self.out)

    def respawn(self, c: Child, restart: dict[str, Any]) -> None:
        """Start a fresh process for ``c`` in the middle of the run (a restart fault)."""
        spawn(c, self.run_dir, self.s, "exec", restart)
        self.write_run_json()  # its pid, for the tools and the tests that clean up after it

    # -------------------------------------------------------------- events

    def pump(self, timeout_s: float) -> list[Any]:
        """Hand what arrived to the parts: data and reports to the collector, presence and
        final Done's to the supervisor, tools' requests to the queue for the clock; return
        what the clock takes (every Done, and the children whose token vanished)."""

        rest = []
        for item in self.bus.poll(timeout_s):
            if isinstance(item, Received):
                msg = item.msg
                if isinstance(msg, Done):
                    if msg.final:
                        self.collector.on_final(msg)
                        self.sup.on_final(msg.node)
                    rest.append(msg)
                elif isinstance(msg, NodeReport):
                    self.collector.on_report(msg)
                else:
                    self.collector.observe(msg)
            elif isinstance(item, Presence):
                gone = self.sup.on_presence(item)
                if gone is not None:
                    rest.append(gone)
            elif isinstance(item, Request):
                if item.topic.startswith(CONTROL_PREFIX):
                    why = request_problem(item.msg, self.s)
                    if why is None:
                        self.requests.append(item)  # kept until a clock takes them (even before tick 0)
                    else:  # every node would ignore it: said here, once, instead
                        say(f"\nrefused a {type(item.msg).__name__} from a tool: {why}")
                else:  # tools may change the radio or the cameras, not speak for a node
                    self.bus.drop("not for tools", item.topic)
        return rest


def request_problem(msg: Any, s: Any) -> str | None:
    """Why a tool's control request names nothing in a run of ``s`` (a robot the fleet does not
    have), as one line; None if it is one to forward."""
    if isinstance(msg, FaultCommand):
        return faults.command_problem(msg, s)
    if isinstance(msg, LinkImpair):
        bad = [i for i in (msg.a, msg.b) if not 0 <= i < s.run.robots]
        if bad:
            return f"no robot {bad[0]} (the run has {s.run.robots} robots: 0-{s.run.robots - 1})"
    return None


def tls_args(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    """``--tls-cert``, ``--tls-key``, ``--tls-ca``, checked: readable PEM files, given together."""
    cert = auth.check_file(getattr(args, "tls_cert", None), "TLS certificate (--tls-cert)")
    key = auth.check_file(getattr(args, "tls_key", None), "TLS key (--tls-key)")
    ca = auth.check_file(getattr(args, "tls_ca", None), "TLS CA certificate (--tls-ca)")
    if (cert is None) != (key is None):
        raise RunError("--tls-cert and --tls-key go together (the router's certificate chain and its key)")
    if cert is not None and ca is None:
        raise RunError("--tls-cert needs --tls-ca (the CA its chain ends in: the nodes check the router against it)")
    if ca is not None and cert is None:
        raise RunError("--tls-ca on the router side goes with --tls-cert and --tls-key")
    return cert, key, ca


def main(s: Any, args: argparse.Namespace, extra_kinds: tuple[str, ...] = (), linger: bool = False) -> int:
    """``fleet run`` with ``--transport zenoh``: run the scenario, print the summary; the
    exit code (0, also when stopped by a signal; 1 if the run stalled). ``linger``: the
    caller exits right after, so SIGINT/SIGTERM stay ignored once the run is over."""
    if args.robot_ids is not None:  # the router side of a split run: the other robots are remote
        multihost.check_ids(args.robot_ids, s.run.robots, f"scenario {s.name}")
    if args.rate is not None and not args.rate > 0:
        raise RunError(f"--rate must be > 0, got {args.rate}")
    tls_args(args)  # before the run directory is made
    if getattr(args, "join", None) is not None:
        raise RunError("--join is for the connecting side (with --connect); the router side writes join.json")
    if getattr(args, "no_access_control", False) and args.listen:
        raise RunError("--no-access-control is for runs on this host only: a --listen run keeps access control on")
    quiet_logging()
    la = Launcher(s, args, extra_kinds)
    la.sup.signals.linger = linger
    return la.execute()
