"""One run split across hosts (fleet.runtime.multihost): the router side runs some robots, connecting
sides run the others. Two hosts are two network namespaces joined by a veth pair, made (and
removed) by the fixture; the other tests run on loopback or need no network at all."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh
from procs import LAUNCH, TICK_S, LauncherProcess, client_of
from procs import inproc_sha as _inproc_sha
from procs import running as _running
from procs import still_running as _alive

from fleet import cli
from fleet import scenario as sc
from fleet.runtime import auth, multihost, rundesc
from fleet.runtime import transport as tr
from fleet.wire import keys

pytestmark = pytest.mark.slow

ADDR_A, ADDR_B = "10.201.0.1", "10.201.0.2"  # the veth pair's /30, inside the test's namespaces only


# ----------------------------------------------------------------------------- helpers


class Side(LauncherProcess):
    """One launcher process (either side), optionally inside a network namespace; its run
    directory is ``tmp/<name>``, stdout and stderr go to files beside it."""

    def __init__(self, tmp: Path, name: str, args: list[str], netns: str | None = None):
        self.dir = tmp / name
        self.out_path, self.err_path = tmp / f"{name}.out", tmp / f"{name}.err"
        prefix = ["ip", "netns", "exec", netns] if netns else []  # exec's the command: same pid
        with open(self.out_path, "w") as out, open(self.err_path, "w") as err:
            self.proc = subprocess.Popen(
                prefix + LAUNCH + args + ["--out", str(self.dir)], stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=tmp
            )
        self.pids: list[int] = []

    def run_json(self, timeout_s: float = 120.0) -> dict[str, Any]:
        """run.json once the side has started its children (router side: its router is open)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                info = json.loads((self.dir / "run.json").read_text())
                if info.get("router_open"):
                    self.pids = list(info["children"].values())
                    return info
            except (OSError, ValueError):
                pass
            assert self.proc.poll() is None, f"exited early: {self.err()}"
            time.sleep(0.05)
        raise AssertionError("run.json never said the side is up")

    def summary(self) -> dict[str, Any]:
        return json.loads((self.dir / "summary.json").read_text())

    def child_pids(self) -> list[int]:
        """The children run.json names (read again: they are written once spawned)."""
        try:
            return list(json.loads((self.dir / "run.json").read_text())["children"].values())
        except (OSError, ValueError, KeyError):
            return self.pids

    def cleanup(self) -> None:
        """Kill the launcher and its children by PID (they die with it anyway)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for pid in set(self.pids + self.child_pids()):
            if _running(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.fixture
def sides(tmp_path: Path) -> Iterator[Any]:
    """``start(name, args, netns=None) -> Side``; every side is killed in teardown."""
    started: list[Side] = []

    def start(name: str, args: list[str], netns: str | None = None) -> Side:
        side = Side(tmp_path, name, args, netns)
        started.append(side)
        return side

    try:
        yield start
    finally:
        for side in started:
            side.cleanup()


# ----------------------------------------------------------------------------- two hosts


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


def _netns_unavailable() -> str | None:
    """Why this machine cannot make network namespaces (None: it can)."""
    if shutil.which("ip") is None:
        return "iproute2 ('ip') is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root ('ip netns add')"
    probe = f"fleetprobe-{os.getpid()}"
    r = _ip("netns", "add", probe)
    if r.returncode != 0:
        return f"'ip netns add' is not permitted here: {r.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


def _ns_pids(ns: str) -> list[int]:
    r = _ip("netns", "pids", ns)
    return [int(p) for p in r.stdout.split()] if r.returncode == 0 else []


@dataclass
class Hosts:
    a: str  # namespace of the router side, ADDR_A on its veth end
    b: str  # namespace of the connecting side, ADDR_B
    made: list[str] = field(default_factory=list)


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    """Two network namespaces ``fleetA-<pid>`` and ``fleetB-<pid>`` joined by a veth pair
    (ADDR_A/30 in A, ADDR_B/30 in B), ``lo`` up in both. Teardown kills whatever still runs
    in them (by PID; only this test starts processes there) and deletes them, veth included."""
    reason = _netns_unavailable()
    if reason:
        pytest.skip(reason)
    pid = os.getpid()
    h = Hosts(f"fleetA-{pid}", f"fleetB-{pid}")

    def ok(r: subprocess.CompletedProcess[str]) -> None:
        assert r.returncode == 0, f"{' '.join(r.args)}: {r.stderr.strip()}"

    try:
        for ns in (h.a, h.b):
            ok(_ip("netns", "add", ns))
            h.made.append(ns)
        ok(_ip("link", "add", "veth-a", "netns", h.a, "type", "veth", "peer", "name", "veth-b", "netns", h.b))
        for ns, dev, addr in ((h.a, "veth-a", ADDR_A), (h.b, "veth-b", ADDR_B)):
            ok(_ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev))
            ok(_ip("-n", ns, "link", "set", "lo", "up"))
            ok(_ip("-n", ns, "link", "set", dev, "up"))
        yield h
    finally:
        for ns in h.made:
            for p in _ns_pids(ns):
                try:
                    os.kill(p, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 10.0
        while any(_alive(_ns_pids(ns)) for ns in h.made) and time.monotonic() < deadline:
            time.sleep(0.05)
        for ns in h.made:
            _ip("netns", "del", ns)  # removes the veth end inside it, and with it the pair


def _free_port_in(ns: str, addr: str) -> int:
    code = f"import socket; s = socket.socket(); s.bind(({addr!r}, 0)); print(s.getsockname()[1])"
    r = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    return int(r.stdout)


def test_a_run_split_across_two_hosts_is_the_single_host_run(hosts, sides):
    """Acceptance: router side in namespace A runs robots 0-4, the connecting side in B runs
    5-9 over the veth pair; the lockstep trajectory is the in-process run's (and so the
    single-host run's), and nothing survives on either side."""
    endpoint = f"tcp/{ADDR_A}:{_free_port_in(hosts.a, ADDR_A)}"
    router = sides(
        "a",
        ["ch4-flock-30", "--robots", "10", "--duration-s", "10", "--no-record", "--listen", endpoint, "--robot-ids", "0-4"],
        netns=hosts.a,
    )
    router.run_json()
    remote = sides("b", ["--connect", endpoint, "--robot-ids", "5-9", *_join(router)], netns=hosts.b)
    want = _inproc_sha(10, 10.0)
    assert router.wait() == 0, router.err()
    assert remote.wait() == 0, remote.err()
    summ, local = router.summary(), remote.summary()
    assert summ["robots"] == 10 and summ["trajectory_sha256"] == want
    assert summ["ticks_completed"] == round(10.0 / TICK_S) and summ["robots_crashed"] == 0
    assert summ["processes"] == 12 and summ["remote_robots"] == "5-9" and summ["malformed_dropped"] == 0
    assert f"waiting for 5 remote robots (ids 5-9) to connect to {endpoint}" in router.err()
    assert local["robot_ids"] == "5-9" and local["robots_finished"] == 5 and local["robots_crashed"] == 0
    assert local["run"] == json.loads((router.dir / "run.json").read_text())["run"]
    assert sorted(p.name for p in router.dir.glob("robot-*.log")) == [f"robot-{i}.log" for i in range(5)]
    assert sorted(p.name for p in remote.dir.glob("robot-*.log")) == [f"robot-{i}.log" for i in range(5, 10)]
    nodes = json.loads((router.dir / "nodes.json").read_text())
    assert all(nodes[f"robot/{i}"]["remote"] and nodes[f"robot/{i}"]["ticks"] == 200 for i in range(5, 10))
    pids = router.child_pids() + remote.child_pids()
    assert len(pids) == 7 + 5 and _alive(pids) == []  # reaped before each launcher exited
    assert _ns_pids(hosts.a) == [] and _ns_pids(hosts.b) == []


# ----------------------------------------------------------------------------- faults (loopback)


def _join(router: Side) -> list[str]:
    """The connecting side's ``--join``: the router side's join file (once its router is open)."""
    router.run_json()
    return ["--join", str(router.dir / "join.json")]


def _wait_tick(router: Side, run: str, k: int, timeout_s: float = 120.0) -> None:
    from fleet.wire.runtime import Tick

    with tr.open_session(client_of(router.dir)) as session:
        bus = tr.Bus(session, run)
        bus.subscribe(keys.CLOCK_TICK)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for item in bus.poll(0.1):
                if isinstance(item, tr.Received) and isinstance(item.msg, Tick) and item.msg.tick >= k:
                    return
    raise AssertionError(f"tick {k} never came")


def test_remote_robots_that_vanish_are_reported_crashed(sides):
    """Three hosts on loopback: a connecting side killed by SIGKILL takes its robot down with
    it, one stopped by SIGTERM stops its robot and exits 0; the router side reports both
    robots crashed (supervision by liveliness) and completes the run with the others."""
    endpoint = tr.free_endpoint()
    router = sides("a", ["--robots", "4", "--duration-s", "30", "--no-record", "--listen", endpoint, "--robot-ids", "0-1"])
    killed = sides("b", ["--connect", endpoint, "--robot-ids", "2", *_join(router)])
    stopped = sides("c", ["--connect", endpoint, "--robot-ids", "3", *_join(router)])
    info = router.run_json()
    killed.run_json()
    stopped.run_json()
    _wait_tick(router, info["run"], 40)
    killed.proc.kill()
    killed.wait()
    assert _alive(killed.child_pids(), 10.0) == []  # died with its launcher (parent-death signal)
    stopped.proc.send_signal(signal.SIGTERM)
    assert stopped.wait(60) == 0, stopped.err()
    assert _alive(stopped.child_pids()) == []
    local = stopped.summary()
    assert local["interrupted"] is True and local["robots_finished"] == 0 and local["robots_crashed"] == 0
    assert router.wait() == 0, router.err()
    summ = router.summary()
    assert summ["robots_crashed"] == 2 and summ["crashed_nodes"] == "robot/2,robot/3"
    assert summ["ticks_completed"] == round(30.0 / TICK_S) and summ["robots_alive_at_end"] == 2
    assert "robot/2 died" in router.err() and "robot/3 died" in router.err()
    assert _alive(router.child_pids()) == []


def test_the_connecting_side_stops_its_robots_when_the_router_side_dies(sides):
    endpoint = tr.free_endpoint()
    router = sides("a", ["--robots", "3", "--duration-s", "3000", "--no-record", "--listen", endpoint, "--robot-ids", "0"])
    remote = sides("b", ["--connect", endpoint, "--robot-ids", "1-2", *_join(router)])
    info = router.run_json()
    remote.run_json()
    _wait_tick(router, info["run"], 40)
    router.proc.kill()
    router.wait()
    assert remote.wait(60) == 1, remote.err()  # the run ended before its robots finished
    assert "the router side's launcher at" in remote.err() and "is gone" in remote.err()
    local = remote.summary()
    assert local["router_gone_early"] is True and local["robots_finished"] == 0 and local["robots_crashed"] == 0
    assert _alive(remote.child_pids()) == [] and _alive(router.child_pids(), 10.0) == []


def test_the_router_side_gives_up_on_remote_robots_that_never_connect(sides):
    router = sides("a", ["--robots", "2", "--duration-s", "2", "--no-record", "--robot-ids", "0", "--wait-s", "2"])
    assert router.wait() == 1
    assert "1 remote robots (ids 1) did not connect within 2 s" in router.err()
    assert router.summary()["ticks_completed"] == 0
    assert _alive(router.child_pids()) == []


# ----------------------------------------------------------------------------- the description


def _description(robots: int = 10, router_ids: range = range(5), started: bool = False, **over: Any) -> bytes:
    s = sc.load("ch4-flock-30").replace(run={"robots": robots})
    payload = rundesc.describe(
        run="ch4-flock-30-0123abcd",
        s=s,
        seed=s.run.seed,
        clock="lockstep",
        rate=1.0,
        router_ids=router_ids,
        remote_ids=sorted(set(range(robots)) - set(router_ids)),
        started=started,
    )
    return json.dumps({**json.loads(payload), **over}).encode() if over else payload


def _check(ids: list[int], payload: bytes, alive: tuple[str, ...] = ()) -> rundesc.RunInfo:
    args = argparse.Namespace(robot_ids=ids, wait_s=1.0, out=None, summary_json=None)
    return multihost.Remote(args, "tcp/127.0.0.1:7447").check(payload, list(alive))


def test_the_description_round_trips():
    info = _check([5, 6, 7, 8, 9], _description())
    s = sc.load("ch4-flock-30").replace(run={"robots": 10})
    assert info.s == s and info.seed == s.run.seed and info.clock == "lockstep" and info.rate == 1.0
    assert info.router_ids == (0, 1, 2, 3, 4) and info.remote_ids == (5, 6, 7, 8, 9) and not info.started
    assert multihost.id_ranges([0, 1, 2, 5, 7, 8]) == "0-2,5,7-8"


@pytest.mark.parametrize(
    "ids, payload, alive, words",
    [
        ([5], b"\x00\xffnot json", (), "malformed run description (not JSON)"),
        ([5], b'{"hello": "world"}', (), "not a fleet run description"),
        ([5], _description(format=2), (), "format 2"),
        ([5], _description(fleet="0.0.1"), (), "version mismatch: the router side runs fleet 0.0.1"),
        ([5], _description(codec_sha="0000"), (), "version mismatch"),
        ([5], _description(scenario={"run": {"robots": "ten"}}), (), "its scenario"),
        ([5], _description(remote_robot_ids=[5, 6]), (), "do not partition the fleet"),
        ([5], _description(seed=1.5), (), "bad 'seed'"),
        ([5], _description(secret="not hex"), (), "bad 'secret'"),
        ([5], _description(started=True), (), "has already started"),
        ([3, 4, 5], _description(), (), "--robot-ids 3-4: the router side of run ch4-flock-30-0123abcd runs these robots itself"),
        ([9, 10, 11], _description(), (), "--robot-ids 10-11: run ch4-flock-30-0123abcd has robots 0-9"),
        ([5, 6], _description(), ("robot/6", "launcher"), "robot 6 already connected to run ch4-flock-30-0123abcd"),
    ],
)
def test_a_bad_description_or_robot_ids_are_refused(ids, payload, alive, words):
    with pytest.raises(cli.ONE_LINE_ERRORS) as exc:
        _check(ids, payload, alive)
    assert words in str(exc.value) and "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- command line


def _one_line_error(r: subprocess.CompletedProcess[str], words: str) -> None:
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines and words in lines[-1] and lines[-1].startswith("error: ")
    assert "Traceback" not in r.stderr and all(not ln.startswith("error") for ln in lines[:-1])


def test_connecting_to_nothing_is_one_line_and_exit_2(tmp_path):
    endpoint = tr.free_endpoint()  # nothing listens there
    r = subprocess.run(
        LAUNCH + ["--connect", endpoint, "--robot-ids", "5-9", "--wait-s", "1"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    _one_line_error(r, f"no router answers at {endpoint}")
    assert not (tmp_path / "runs").exists()


def test_a_router_that_is_not_a_fleet_run_is_one_line_and_exit_2(tmp_path):
    endpoint = tr.free_endpoint()
    with tr.open_session(tr.router_config([endpoint]), timeout_s=0.0) as session:
        q = session.declare_queryable(keys.RUN_INFO, lambda query: query.reply(keys.RUN_INFO, b"<html>hello</html>"))
        r = subprocess.run(
            LAUNCH + ["--connect", endpoint, "--robot-ids", "5", "--wait-s", "20"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        q.undeclare()
    _one_line_error(r, f"{endpoint} sent a malformed run description (not JSON)")


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--connect", "tcp/127.0.0.1:7447"], "--connect needs --robot-ids"),
        (["--connect", "tcp/127.0.0.1:7447", "--robot-ids", "5", "--listen", "tcp/127.0.0.1:7448"], "exclude each other"),
        (["ch4-turn-20", "--connect", "tcp/127.0.0.1:7447", "--robot-ids", "5"], "drop 'ch4-turn-20'"),
        (["--connect", "tcp/127.0.0.1:7447", "--robot-ids", "5", "--seed", "3", "--loss", "0.1"], "drop --seed, --loss"),
        (["--connect", "127.0.0.1:7447", "--robot-ids", "5"], "wants a Zenoh endpoint"),
        (["--connect", "tcp/127.0.0.1:7447", "--robot-ids", "5,5"], "more than once"),
        (["--connect", "tcp/127.0.0.1:7447", "--robot-ids", "5", "--viewer"], "makes the recording"),
        (["--robots", "10", "--robot-ids", "8-12", "--no-record"], "--robot-ids 10-12: scenario ch4-flock-30 has robots 0-9"),
        (["--transport", "inproc", "--robot-ids", "1"], "drop --listen/--robot-ids"),
    ],
)
def test_bad_multihost_arguments_are_one_line_and_exit_2(tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", *argv]) == 2  # refused before any process, session or run directory
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "runs").exists()


# ----------------------------------------------------------------------------- TLS (loopback)


def test_a_tls_split_run_works_and_a_plain_tcp_client_cannot_join(sides):
    """``--listen tls/...``: the launcher makes a CA for the run and a certificate for its
    address, the connecting side checks the router against the CA in join.json; the run is
    the single-host run. Neither plain tcp on that port, nor TLS without the CA, nor TLS with
    the CA but no credential gets a session."""
    port = tr.free_endpoint().rsplit(":", 1)[1]
    endpoint = f"tls/127.0.0.1:{port}"
    router = sides("a", ["--robots", "4", "--duration-s", "5", "--no-record", "--listen", endpoint, "--robot-ids", "0-1"])
    info = router.run_json()
    join = json.loads((router.dir / "join.json").read_text())
    assert stat.S_IMODE((router.dir / "join.json").stat().st_mode) == 0o600
    assert sorted(join["credentials"]) == ["remote", "robot-2", "robot-3", "tool"] and "BEGIN CERTIFICATE" in join["ca_pem"]
    assert info["tls_ca"] and "secret" not in join
    ca = router.dir / "auth" / "ca.pem"
    cred = auth.Credential("robot-2", join["credentials"]["robot-2"])
    for conf in (
        tr.client_config([f"tcp/127.0.0.1:{port}"], cred),
        tr.client_config([endpoint], cred),  # no CA: the router's certificate is not trusted
        tr.client_config([endpoint], None, ca),  # no credential
    ):
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf).close()
    remote = sides("b", ["--connect", endpoint, "--robot-ids", "2-3", *_join(router)])
    assert router.wait() == 0, router.err()
    assert remote.wait() == 0, remote.err()
    summ, local = router.summary(), remote.summary()
    assert summ["trajectory_sha256"] == _inproc_sha(4, 5.0) and summ["robots_crashed"] == 0
    assert local["robots_finished"] == 2
    assert json.loads((remote.dir / "run.json").read_text())["tls_ca"]
