"""``fleet bench floor``: the floor a robot process costs, and the emulator's overhead above it.

The *floor* is a bare process doing exactly a robot's publish/subscribe pattern and nothing
else: one Zenoh client session of the run's router (Zenoh's runtimes on one worker thread,
as :mod:`fleet.runtime.host` configures a node), the robot's subscribers (its listening
area's cells of simulator states, the target, the fusion center's poses, live radio
changes, the clock), its liveliness token and its four publishers with the same keys
(:mod:`fleet.wire.keys`), the same payload and attachment sizes (stamp and signature) and
the same rates (20 Hz truth and telemetry, 10 Hz simulator state, 1 Hz radio statistics),
ticking on the wall clock from a shared epoch. Its samples come as a vehicle's do (handed to
one queue on Zenoh's thread, :class:`fleet.runtime.transport.Bus` ``direct``); it reads every
sample's payload and attachment out of Zenoh, but decodes, signs, checks and computes
nothing. The bench process (in a subprocess of its own) is the router and publishes the target's state and an
fix for every robot on its key at the positioning service's rate, as the other two nodes would.
``N`` floor processes run at once, placed where the fleet of ``fleet bench scale`` starts.

The *lockstep floor* is the same processes on the lockstep clock's pattern: the bench process
is the coordinator too (as the launcher is), it publishes tick ``k`` (a payload of the size
the emulator's vehicles' tick has at ``N`` robots: its manifest of every robot's records but
their reports to the ground) and, when
every floor robot's ``Done`` of tick ``k`` is in, tick ``k + 1``; on tick ``k`` a floor robot
reads what has arrived, publishes what a robot publishes and its ``Done`` (every sample with
``BLOCK``, as a lockstep node), and waits for nothing else. Its RTF is how fast a lockstep
run of ``N`` processes over this router can go on this machine with no emulator in it.

Beside it, in the same run of the command: the emulator's real robot processes at the same
``N`` on the same clock (``fleet bench scale``'s scenario), their CPU split per thread from
``/proc`` (the Python thread, Zenoh's threads), and a cProfile of a few robot processes of
a second run (``FLEET_PROFILE``, thread CPU time), whose shares split the Python thread into
parts: control (``RobotNode.tick``), decode/encode (the codec and the run checks, in Python),
signing (keyed BLAKE2b), calls into Zenoh, compiled receiving (``fleet.wire._wire.drain``:
reading samples out of Zenoh, checking and decoding them in one C call), and the rest of the
runtime (the host's loop, inbox, outbox, bus).
Numbers are CPU seconds per robot per simulated second (1.0 = one core busy), medians over
``repeats`` with min and max.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pstats
import queue
import resource
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from fleet.bench import footer, kill_all, machine, ratio, say, sizes_text, spread
from fleet.bench.runtime import node_env, run_launcher, scenario_file

PROFILED_ROBOTS = 3  # robot processes profiled in the profiled run (more would slow the run itself)
READY_TIMEOUT_S = 120.0
START_DELAY_S = 1.0  # the epoch is this far after the last floor process is ready
TAG_BYTES = 16
STAMP_BYTES = 8
PARTS = ("control", "decode/encode", "signing", "zenoh calls", "compiled receiving", "runtime rest")


# ----------------------------------------------------------------------------- one floor run


def _publisher(z: Any, run: str, topic: str, clock: str, cell: Any = None) -> Any:
    """A publisher on ``topic`` (in ``cell``) with the congestion control a node of ``clock``
    gives it (:func:`fleet.runtime.transport.congestion_control`)."""
    from fleet.runtime import transport
    from fleet.wire import keys
    from fleet.wire import messages as m

    cc = transport.congestion_control(m.type_of(topic), lossy=clock == "realtime")
    return z.declare_publisher(keys.data_key(run, topic, cell), congestion_control=cc)


def _every(s: Any) -> tuple[int, int, int]:
    """Ticks between a robot's simulator states, between its radio statistics, and between
    the positioning service's fixes, in scenario ``s``."""
    tick_s = s.run.tick_s
    return (
        max(1, round(s.radio.period_s / tick_s)),
        max(1, round(1.0 / tick_s)),
        max(1, round(1.0 / (s.positioning.rate_hz * tick_s))),
    )


def _services(z: Any, run: str, n: int, s: Any, pay: dict[str, Any], clock: str) -> Any:
    """The target's and the positioning service's part, on the router's session (publishers as
    a node of ``clock`` declares them): ``serve(k)`` publishes the target's state at tick ``k``
    and, at the positioning service's rate, every robot's fix."""
    from fleet.wire import keys

    p_target = _publisher(z, run, keys.TARGET, clock)
    p_poses = [_publisher(z, run, keys.POSE.format(robot_id=i), clock) for i in range(n)]
    fix_every = _every(s)[2]
    att = bytes(STAMP_BYTES + TAG_BYTES)

    def serve(k: int) -> None:
        p_target.put(pay["target"], attachment=att)
        if k % fix_every == 0:
            for pub, payload in zip(p_poses, pay["poses"]):
                pub.put(payload, attachment=att)

    return serve


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _payloads(n: int) -> dict[str, Any]:
    """Payloads of the sizes the robot's messages encode to (the real codec), and the poses."""
    from fleet import plugins
    from fleet.wire import messages as m
    from fleet.wire import runtime as rt

    plugins.load()
    return {
        "sim": m.encode(m.SimState(0, 2, 0.1, 1.0, 1.0, 0.5, 1.0, 0.1, 1.0, 1.0)),
        "truth": m.encode(m.Truth(0, 2, 0.1, 1.0, 1.0, 0.5, 1.0, 0.1)),
        "telemetry": m.encode(m.Telemetry(0, 2, 0.1, *([1.0] * 14), 3, 0.1, 0, 0)),
        "stats": m.encode(m.RadioStats(0, 20, 10, 30, 28, 1, 1, 0, 0, ((0, 28), (50, 0), (100, 0)))),
        "target": m.encode(m.TargetState(2, 0.1, 1.0, 1.0, 0.5, 1.0, 0.0)),
        "poses": [m.encode(m.PoseFix(i, 2, 0.1, 0.05, 1.0, 1.0, 0.5, 0.01, 0.01, 3)) for i in range(n)],
        "done": m.encode(
            rt.Done(0, 2, False, ((m.SimState.TYPE, 0, 1, 1), (m.Truth.TYPE, 0, -1, 1), (m.Telemetry.TYPE, 0, -1, 1)))
        ),
    }


def _tick_payloads(n: int, cells_of: list[int]) -> dict[tuple[bool, bool, bool], bytes]:
    """The lockstep tick's payload by what tick ``k - 1`` held (simulator states, fixes,
    radio statistics): the vehicles' tick of the emulator at ``n`` robots, its manifest the
    records the emulator's would list but the vehicles' reports to the ground
    (:class:`fleet.wire.runtime.VehicleTick`)."""
    from fleet.wire import messages as m
    from fleet.wire import runtime as rt

    out = {}
    for sims in (False, True):
        for fixes in (False, True):
            for stats in (False, True):
                recs = [(m.TargetState.TYPE, -1, -1, 1)]
                for i in range(n):
                    recs += [(m.Truth.TYPE, i, -1, 1), (m.Telemetry.TYPE, i, -1, 1)]
                    recs += [(m.SimState.TYPE, i, cells_of[i], 1)] if sims else []
                    recs += [(m.PoseFix.TYPE, i, -1, 1)] if fixes else []
                    recs += [(m.RadioStats.TYPE, i, -1, 1)] if stats else []
                out[(sims, fixes, stats)] = m.encode(rt.published(rt.Tick(1, False, 0.0, 1.0, rt.merge([tuple(recs)])), n)[1])
    return out


def _floor_robot(
    i: int, endpoint: str, run: str, cell: Any, area: Any, ticks: int, s: Any, pay: dict[str, Any], out: Path, clock: str
) -> None:
    """One floor process (forked): a robot's pattern, no control; writes its numbers to ``out``.
    ``realtime``: each tick at its wall-clock time from the epoch the coordinator sends;
    ``lockstep``: each tick when the coordinator's tick comes, then its ``Done`` (it reads what
    has arrived and does not wait for the tick's inputs: a floor waits for nothing it need not)."""
    from fleet.runtime import die_with_parent, host

    os.environ["ZENOH_RUNTIME"] = host.NODE_ZENOH_RUNTIME
    die_with_parent(os.getppid())
    try:
        os.nice(host.NODE_NICE)
    except OSError:
        pass
    import zenoh

    from fleet.runtime import transport
    from fleet.wire import keys

    tick_s = s.run.tick_s
    radio_every, stats_every, _ = _every(s)
    with transport.closing(transport.open_session(transport.client_config([endpoint]), timeout_s=60.0)) as z:
        data: queue.SimpleQueue[Any] = queue.SimpleQueue()  # as a vehicle's bus: one queue, fed on Zenoh's thread

        def into_queue(k: str) -> Any:
            return z.declare_subscriber(k, zenoh.handlers.Callback(data.put, indirect=False))

        subs = [into_queue(keys.subscriber_key(run, keys.ROBOT_SIM, c)) for c in sorted(area)]
        subs += [into_queue(keys.key(run, t)) for t in (keys.TARGET, keys.POSE.format(robot_id=i), keys.IMPAIR)]
        sub_clock = z.declare_subscriber(keys.key(run, keys.CLOCK_TICK), zenoh.handlers.FifoChannel(transport.FIFO_CAPACITY))
        token = z.liveliness().declare_token(keys.liveliness_key(run, f"robot/{i}"))

        p_sim = _publisher(z, run, keys.sim(i), clock, cell)
        p_truth = _publisher(z, run, keys.TRUTH.format(robot_id=i), clock)
        p_tel = _publisher(z, run, keys.TELEMETRY.format(robot_id=i), clock)
        p_stats = _publisher(z, run, keys.STATS.format(robot_id=i), clock)
        p_done = _publisher(z, run, keys.CLOCK_DONE.format(robot_id=i), clock) if clock == "lockstep" else None
        (out.parent / f"ready-{i}").touch()
        tag = bytes(TAG_BYTES)

        def tick(k: int) -> int:
            """Tick ``k``: read every sample that has arrived, publish what a robot does; how many read."""
            got = 0
            for _ in range(data.qsize()):
                sample = data.get_nowait()
                sample.payload.to_bytes()
                if (att := sample.attachment) is not None:
                    att.to_bytes()
                got += 1
            att = struct.pack("<q", k) + tag
            if (k + 1) % radio_every == 0:
                p_sim.put(pay["sim"], attachment=att)
            p_truth.put(pay["truth"], attachment=att)
            p_tel.put(pay["telemetry"], attachment=att)
            if (k + 1) % stats_every == 0:
                p_stats.put(pay["stats"], attachment=att)
            if p_done is not None:
                p_done.put(pay["done"], attachment=att)
            return got

        received = misses = ran = 0
        if p_done is not None:
            c0 = w0 = None
            while True:
                t = sub_clock.recv()
                t.payload.to_bytes()
                att = t.attachment.to_bytes()
                k, final = LOCKSTEP_STAMP.unpack_from(att)
                if final:
                    break
                if k < 0:  # the coordinator's roll call: answer each
                    p_done.put(pay["done"], attachment=att)
                    continue
                if c0 is None:
                    c0, w0 = _cpu_s(), time.time()
                received += tick(k)
                ran += 1
            cpu, wall = (_cpu_s() - c0, time.time() - w0) if c0 is not None and w0 is not None else (0.0, 0.0)
        else:
            (epoch,) = struct.unpack("<d", sub_clock.recv().payload.to_bytes())
            while time.time() < epoch:
                time.sleep(max(0.0, epoch - time.time()))
            c0, w0 = _cpu_s(), time.time()
            for k in range(ticks):
                due = epoch + k * tick_s
                if (wait := due - time.time()) > 0:
                    time.sleep(wait)
                received += tick(k)
                misses += time.time() > due + tick_s
            cpu, wall, ran = _cpu_s() - c0, time.time() - w0, ticks
        token.undeclare()
    out.write_text(json.dumps({"cpu_s": cpu, "wall_s": wall, "received": received, "ticks": max(ran, 1), "misses": misses}))


LOCKSTEP_STAMP = struct.Struct("<q?")  # the floor's lockstep tick: its number and whether it is the last
HELLO_S = 0.05  # the coordinator's roll call (tick -1) goes out this often until every floor robot answered


def _coordinate(
    z: Any, run: str, n: int, ticks: int, s: Any, pay: dict[str, Any], tick_pay: dict[Any, bytes]
) -> tuple[float, float]:
    """The lockstep floor's coordinator, on the router's session (as the launcher's clock is):
    a roll call until every robot answered, then each tick, the target and (at the positioning
    service's rate) every robot's fix, and the next tick once every robot's ``Done`` is here;
    the collector's subscribers to the robots' truth and telemetry read what they hear. The
    wall time from tick 0 to the last ``Done`` and this process's CPU over it."""
    import zenoh

    from fleet.wire import keys

    done: queue.SimpleQueue[Any] = queue.SimpleQueue()
    heard: queue.SimpleQueue[Any] = queue.SimpleQueue()
    subs = [z.declare_subscriber(keys.key(run, keys.CLOCK_DONE_ALL), zenoh.handlers.Callback(done.put, indirect=False))]
    for pat in (keys.ROBOT_TRUTH, keys.ROBOT_TELEMETRY):
        subs.append(z.declare_subscriber(keys.key(run, pat), zenoh.handlers.Callback(heard.put, indirect=False)))

    p_tick = _publisher(z, run, keys.CLOCK_TICK, "lockstep")
    serve = _services(z, run, n, s, pay, "lockstep")
    tag = bytes(TAG_BYTES)
    answered: set[str] = set()
    deadline = time.monotonic() + READY_TIMEOUT_S
    while len(answered) < n:
        if time.monotonic() > deadline:
            raise RuntimeError(f"floor: only {len(answered)} of {n} processes answered the roll call")
        p_tick.put(tick_pay[(False, False, False)], attachment=LOCKSTEP_STAMP.pack(-1, False) + tag)
        with contextlib.suppress(queue.Empty):
            while True:
                answered.add(str(done.get(timeout=HELLO_S).key_expr))
    time.sleep(HELLO_S)  # the last answers of the roll call
    while not done.empty():
        done.get_nowait()
    radio_every, stats_every, fix_every = _every(s)
    c0, w0 = _cpu_s(), time.time()
    for k in range(ticks):
        was = (k % radio_every == 0 and k > 0, k > 0 and (k - 1) % fix_every == 0, k % stats_every == 0 and k > 0)
        p_tick.put(tick_pay[was], attachment=LOCKSTEP_STAMP.pack(k, False) + tag)
        serve(k)
        got = 0
        while got < n:  # this tick's (a late answer to the roll call is not)
            d = done.get(timeout=READY_TIMEOUT_S)
            d.payload.to_bytes()
            got += struct.unpack_from("<q", d.attachment.to_bytes())[0] == k
        while not heard.empty():
            sample = heard.get_nowait()
            sample.payload.to_bytes()
            sample.attachment.to_bytes()
    wall, cpu = time.time() - w0, _cpu_s() - c0
    p_tick.put(tick_pay[(False, False, False)], attachment=LOCKSTEP_STAMP.pack(ticks, True) + tag)
    for sub in subs:
        sub.undeclare()
    return wall, cpu


def _pace(z: Any, run: str, n: int, ticks: int, s: Any, pay: dict[str, Any]) -> float:
    """The real-time floor's coordinator, on the router's session: the epoch, sent until it is
    due (a subscriber may be declared but not yet known), then at each tick's wall-clock time
    the target and (at the positioning service's rate) every robot's fix; this process's CPU
    when the ticks began."""
    from fleet.wire import keys

    epoch = time.time() + START_DELAY_S
    while time.time() < epoch - 0.05:
        z.put(keys.key(run, keys.CLOCK_TICK), struct.pack("<d", epoch))
        time.sleep(0.05)
    c0 = _cpu_s()
    serve = _services(z, run, n, s, pay, "realtime")
    for k in range(ticks):
        if (wait := epoch + k * s.run.tick_s - time.time()) > 0:
            time.sleep(wait)
        serve(k)
    return c0


def run_floor(n: int, duration_s: float, tmp: Path, clock: str = "realtime") -> dict[str, Any]:
    """``n`` floor processes for ``duration_s`` of ``clock`` (run in a process of its own: it
    forks before it opens any Zenoh session); their numbers and the router's."""
    from fleet import scenario
    from fleet.nodes.robot import initial_poses
    from fleet.sim import cells

    s = scenario.load(str(scenario_file(tmp, n)))  # before tmp is this run's own
    rs = s.radio
    poses = initial_poses(s, 0)
    pay = _payloads(n)
    ticks = max(1, round(duration_s / s.run.tick_s))
    from fleet.runtime import transport

    endpoint = transport.free_endpoint()
    run = f"floor{os.getpid()}"
    tmp = Path(tempfile.mkdtemp(dir=tmp))  # this run's own: ready and result files of no other
    outs = [tmp / f"floor-{i}.json" for i in range(n)]
    pids = []
    try:
        cell_ids = [cells.cell_id(cells.cell_of(x, y, rs.cell_m)) if rs.cell_m > 0 else -1 for x, y, _ in poses]
        for i, (x, y, _) in enumerate(poses):
            cell = cells.cell_of(x, y, rs.cell_m) if rs.cell_m > 0 else None
            area = cells.area(x, y, rs.range_m, rs.cell_margin_m, rs.cell_m).cells if rs.cell_m > 0 else [None]
            pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    _floor_robot(i, endpoint, run, cell, area, ticks, s, pay, outs[i], clock)
                    code = 0
                finally:
                    os._exit(code)
            pids.append(pid)
        with transport.closing(transport.open_session(transport.router_config([endpoint]))) as z:
            deadline = time.monotonic() + READY_TIMEOUT_S
            while sum((tmp / f"ready-{i}").exists() for i in range(n)) < n:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"floor: only some of {n} processes got ready")
                time.sleep(0.05)
            if clock == "lockstep":
                wall, router_cpu = _coordinate(z, run, n, ticks, s, pay, _tick_payloads(n, cell_ids))
            else:
                c0 = _pace(z, run, n, ticks, s, pay)
            for pid in pids:
                os.waitpid(pid, 0)
            pids = []
            if clock != "lockstep":  # the router's CPU until every floor robot is done
                router_cpu = _cpu_s() - c0
    finally:
        kill_all(pids)
    rows = [json.loads(p.read_text()) for p in outs]
    sim_s = ticks * s.run.tick_s
    out = {
        "robots": n,
        "clock": clock,
        "sim_s": sim_s,
        "cpu_per_sim_s": [r["cpu_s"] / sim_s for r in rows],
        "received_per_tick": statistics.fmean(r["received"] / r["ticks"] for r in rows),
        "deadline_miss_rate": sum(r["misses"] for r in rows) / sum(r["ticks"] for r in rows),
        "router_cpu_per_sim_s": router_cpu / sim_s,
    }
    if clock == "lockstep":
        out.update(wall_s=wall, real_time_factor=sim_s / wall)
    return out


def floor(n: int, duration_s: float, tmp: Path, clock: str = "realtime") -> dict[str, Any]:
    """:func:`run_floor` in a fresh interpreter (this process may have opened Zenoh sessions:
    no fork after that); its result."""
    out = tmp / f"floor-result-{time.monotonic_ns()}.json"
    cmd = [sys.executable, "-m", "fleet.bench.floor", str(n), repr(duration_s), str(tmp), str(out), clock]
    proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True, env=node_env(), timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"floor run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(out.read_text())


# ----------------------------------------------------------------------------- the emulator beside it


def _threads_cpu_s(pid: int) -> dict[int, float] | None:
    """CPU seconds of each thread of a process, from ``/proc``; None if it is gone."""
    tck = os.sysconf("SC_CLK_TCK")
    out = {}
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            out[int(tid)] = (int(fields[11]) + int(fields[12])) / tck
    except (OSError, ValueError, IndexError):
        return None
    return out


def emulator(n: int, duration_s: float, tmp: Path, profile_dir: Path | None = None, clock: str = "realtime") -> dict[str, Any]:
    """The emulator's run of ``n`` robot processes on ``clock``; the robots' CPU per sim second,
    split per thread (``/proc``, from each robot's ready line to its last sample)."""
    stamp = time.monotonic_ns()
    out, run_dir = tmp / f"summary-{stamp}.json", tmp / f"run-{stamp}"
    cmd = [sys.executable, "-m", "fleet.cli", "run", str(scenario_file(tmp, n)), "--duration-s", repr(duration_s),
           "--clock", clock, "--no-record", "--summary-json", str(out), "--out", str(run_dir)]  # fmt: skip
    first: dict[int, dict[int, float]] = {}
    last: dict[int, dict[int, float]] = {}  # every thread's newest figure (a thread that ended keeps its last)

    def sample(proc: subprocess.Popen[str]) -> None:
        robots: dict[str, int] = {}
        while proc.poll() is None:
            if not robots:
                try:
                    children = json.loads((run_dir / "run.json").read_text()).get("children", {})
                    robots = {name: pid for name, pid in children.items() if name.startswith("robot/")}
                except (OSError, ValueError):
                    pass
            for name, pid in robots.items():
                if pid not in first:
                    try:
                        ready = " ready after " in (run_dir / f"{name.replace('/', '-')}.log").read_text()
                    except OSError:
                        ready = False
                    if ready and (got := _threads_cpu_s(pid)) is not None:
                        first[pid] = got
                elif (got := _threads_cpu_s(pid)) is not None:
                    last.setdefault(pid, {}).update(got)
            time.sleep(0.2)

    env_prof = {} if profile_dir is None else {"FLEET_PROFILE": str(profile_dir), "FLEET_PROFILE_NODES": profiled(n)}
    old = {k: os.environ.get(k) for k in env_prof}
    os.environ.update(env_prof)
    try:
        proc, err, _ = run_launcher(cmd, tmp, run_dir, sample)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if proc.returncode != 0:
        raise RuntimeError(f"emulator run failed ({proc.returncode}): {err[-2000:]}")
    summ = json.loads(out.read_text())
    sim = summ["duration_s"]
    pids = [p for p in last if p in first]
    main = [(last[p][p] - first[p].get(p, 0.0)) / sim for p in pids]
    other = [sum(c - first[p].get(t, 0.0) for t, c in last[p].items() if t != p) / sim for p in pids]
    return {
        "robots": n,
        "sim_s": sim,
        "real_time_factor": summ["real_time_factor"],
        "deadline_miss_rate": summ["deadline_miss_rate"],
        "robot_cpu_per_sim_s_summary": summ["cpu_s_robot_mean"] / sim,  # the process's whole life
        "robot_cpu_per_sim_s": statistics.fmean(a + b for a, b in zip(main, other)) if main else None,
        "robot_main_thread_cpu_per_sim_s": statistics.fmean(main) if main else None,
        "robot_zenoh_threads_cpu_per_sim_s": statistics.fmean(other) if other else None,
        "launcher_cpu_per_sim_s": summ["cpu_s_launcher_run"] / sim,
        "robots_sampled": len(pids),
    }


def profiled(n: int) -> str:
    """The nodes profiled in the profiled run: a few robots spread over the fleet."""
    ids = sorted({0, n // 2, n - 1})[:PROFILED_ROBOTS]
    return ",".join(f"robot/{i}" for i in ids)


def _part(file: str, fn: str) -> str | None:
    """Which part a function's inclusive time is (None: look inside it)."""
    f = file.replace(os.sep, "/")
    if f.endswith("fleet/nodes/robot.py") and fn == "tick":
        return "control"
    if f.endswith("fleet/wire/messages.py") and fn in ("encode", "decode"):
        return "decode/encode"
    if f.endswith("fleet/wire/limits.py") and fn == "check":
        return "decode/encode"
    python_path = (
        f.endswith("fleet/runtime/transport.py") and fn == "sign_py"
    ) or fn == "<built-in method _hashlib.compare_digest>"
    if python_path or fn.endswith(("_wire.sign>", "_wire.verify>")):  # or the compiled one (fleet/wire/_wire.c)
        return "signing"
    return None


def _zenoh_call(file: str, fn: str) -> bool:
    return file == "~" and ("zenoh" in fn.lower() or any(w in fn for w in ("try_recv", "'put'", "to_bytes", "declare_")))


def shares(profiles: list[Path]) -> dict[str, float]:
    """The share of each part in the profiled Python threads' CPU time (mean over profiles)."""
    out = {p: 0.0 for p in PARTS}
    for path in profiles:
        st = pstats.Stats(str(path))
        total = st.total_tt  # type: ignore[attr-defined]
        got = {p: 0.0 for p in PARTS}
        for (file, _, fn), (_, _, tt, ct, _) in st.stats.items():  # type: ignore[attr-defined]
            part = _part(file, fn)
            if part is not None:
                got[part] += ct
            elif _zenoh_call(file, fn):
                got["zenoh calls"] += tt
            elif fn.endswith("_wire.drain>"):  # reading, checking and decoding samples in one C call:
                got["compiled receiving"] += tt  # its own time (a sample it leaves to Python is timed there)
        got["runtime rest"] = max(0.0, total - sum(got.values()))
        for p in PARTS:
            out[p] += got[p] / total / len(profiles) if total else 0.0
    return out


# ----------------------------------------------------------------------------- the benchmark


CLOCKS = ("realtime", "lockstep")


def _row(n: int, runs: dict[str, list[Any]]) -> dict[str, Any]:
    """What a robot cost at ``n`` robots, floor against emulator, either clock."""
    fl = [statistics.fmean(r["cpu_per_sim_s"]) for r in runs["floor"]]
    em = [r["robot_cpu_per_sim_s"] or r["robot_cpu_per_sim_s_summary"] for r in runs["emu"]]
    med = statistics.median
    return {
        "robots": n,
        "floor_cpu_per_sim_s": spread(fl),
        "emulator_cpu_per_sim_s": spread(em),
        "emulator_over_floor": ratio(med(em), med(fl)),
        "floor_received_per_tick": med(r["received_per_tick"] for r in runs["floor"]),
        "floor_router_cpu_per_sim_s": med(r["router_cpu_per_sim_s"] for r in runs["floor"]),
        "emulator_launcher_cpu_per_sim_s": med(r["launcher_cpu_per_sim_s"] for r in runs["emu"]),
        "runs": runs,
    }


def _realtime_row(n: int, runs: dict[str, list[Any]]) -> dict[str, Any]:
    """:func:`_row` and how late each ran (deadline misses), with the emulator's RTF."""
    med = statistics.median
    return {
        **_row(n, runs),
        "floor_deadline_miss_rate": med(r["deadline_miss_rate"] for r in runs["floor"]),
        "emulator_real_time_factor": med(r["real_time_factor"] for r in runs["emu"]),
        "emulator_deadline_miss_rate": med(r["deadline_miss_rate"] for r in runs["emu"]),
    }


def _lockstep_row(n: int, runs: dict[str, list[Any]]) -> dict[str, Any]:
    """:func:`_row` and how fast each ran (RTF)."""
    fl_rtf = [r["real_time_factor"] for r in runs["floor"]]
    em_rtf = [r["real_time_factor"] for r in runs["emu"]]
    return {
        **_row(n, runs),
        "floor_real_time_factor": spread(fl_rtf),
        "emulator_real_time_factor": spread(em_rtf),
        "floor_over_emulator_rtf": ratio(statistics.median(fl_rtf), statistics.median(em_rtf)),
    }


def _parts(n: int, duration_s: float, tmp: Path, clock: str, row: dict[str, Any]) -> dict[str, Any]:
    """A robot's CPU at ``n`` robots on ``clock`` split into parts: the shares of a profiled
    run's Python threads (:func:`shares`) times the Python thread's CPU of ``row``'s runs,
    beside their Zenoh threads' and the floor's."""
    pdir = tmp / f"profiles-{clock}"
    pdir.mkdir()
    emulator(n, duration_s, tmp, profile_dir=pdir, clock=clock)
    files = sorted(pdir.glob("robot-*.prof"))
    emu = row["runs"]["emu"]
    py = statistics.median(r["robot_main_thread_cpu_per_sim_s"] or 0.0 for r in emu)
    zt = statistics.median(r["robot_zenoh_threads_cpu_per_sim_s"] or 0.0 for r in emu)
    sh = shares(files) if files else {p: float("nan") for p in PARTS}
    per = {p: sh[p] * py for p in PARTS}
    per["zenoh threads"] = zt
    fl = row["floor_cpu_per_sim_s"]["median"]
    return {
        "robots": n,
        "clock": clock,
        "profiles": len(files),
        "python_thread_cpu_per_sim_s": py,
        "zenoh_threads_cpu_per_sim_s": zt,
        "shares_of_python_thread": sh,
        "cpu_per_sim_s": per,
        "sum_cpu_per_sim_s": sum(per.values()),
        "floor_cpu_per_sim_s": fl,
        "above_floor_cpu_per_sim_s": sum(per.values()) - fl,
    }


def main(
    sizes: list[int], duration_s: float = 20.0, repeats: int = 1, profile: bool = True, clocks: tuple[str, ...] = CLOCKS
) -> dict[str, Any]:
    """Floor and emulator at every size and clock, interleaved ``repeats`` times; a robot's
    parts on each clock at the largest size, from a profiled run; the report."""
    at_start = machine()
    parts = lockstep_parts = None
    with tempfile.TemporaryDirectory(prefix="bench-floor-") as d:
        tmp = Path(d)
        got: dict[tuple[str, int], dict[str, list[Any]]] = {(c, n): {"floor": [], "emu": []} for c in clocks for n in sizes}
        for _ in range(repeats):
            for n in sizes:
                for c in clocks:
                    f, e = floor(n, duration_s, tmp, c), emulator(n, duration_s, tmp, clock=c)
                    got[(c, n)]["floor"].append(f)
                    got[(c, n)]["emu"].append(e)
                    say(f"  {c} floor {n}: {statistics.fmean(f['cpu_per_sim_s']):.4f} CPU s/sim s"
                        + (f" RTF {f['real_time_factor']:.2f}" if c == "lockstep" else "")
                        + f", emulator {e['robot_cpu_per_sim_s'] or math.nan:.4f}"
                        + (f" RTF {e['real_time_factor']:.2f}" if c == "lockstep" else ""))  # fmt: skip
        lockstep_rows = [_lockstep_row(n, got[("lockstep", n)]) for n in sizes] if "lockstep" in clocks else []
        rows = [_realtime_row(n, got[("realtime", n)]) for n in sizes] if "realtime" in clocks else []
        if profile and rows:
            parts = _parts(sizes[-1], duration_s, tmp, "realtime", rows[-1])
        if profile and lockstep_rows:
            lockstep_parts = _parts(sizes[-1], duration_s, tmp, "lockstep", lockstep_rows[-1])
    return {
        "benchmark": "floor",
        "command": f"fleet bench floor --sizes {sizes_text(sizes)} --clocks {','.join(clocks)} --duration-s {duration_s:g} "
        f"--repeats {repeats}" + ("" if profile else " --no-profile"),
        "params": {"sizes": sizes, "clocks": list(clocks), "duration_s": duration_s, "repeats": repeats, "profile": profile},
        "machine_at_start": at_start,
        "machine": machine(),
        "rows": rows,
        "lockstep_rows": lockstep_rows,
        "parts": parts,
        "lockstep_parts": lockstep_parts,
    }


def _f(v: Any, fmt: str) -> str:
    return "nan" if v is None else format(v, fmt)


def _range(x: dict[str, float], fmt: str) -> str:
    return f"{x['median']:{fmt}} ({x['min']:{fmt}}-{x['max']:{fmt}})"


def render(report: dict[str, Any]) -> str:
    out = []
    if report["rows"]:
        out += [
            "Real time:\n",
            "| robots | floor CPU s/sim s (min-max) | emulator robot CPU s/sim s (min-max) | emulator / floor "
            "| floor received /tick | floor misses | emulator RTF | emulator misses |",
            "|---|---|---|---|---|---|---|---|",
        ]
    for r in report["rows"]:
        f, e = r["floor_cpu_per_sim_s"], r["emulator_cpu_per_sim_s"]
        out.append(
            f"| {r['robots']} | {f['median']:.4f} ({f['min']:.4f}-{f['max']:.4f}) | {e['median']:.4f} ({e['min']:.4f}-{e['max']:.4f}) "
            f"| {_f(r['emulator_over_floor'], '.2f')} | {r['floor_received_per_tick']:.1f} | {100 * r['floor_deadline_miss_rate']:.0f} % "
            f"| {_f(r['emulator_real_time_factor'], '.2f')} | {100 * r['emulator_deadline_miss_rate']:.0f} % |"
        )
    if report.get("lockstep_rows"):
        head = (
            "| robots | floor RTF (min-max) | emulator RTF (min-max) | floor / emulator | floor robot CPU s/sim s "
            "| emulator robot CPU s/sim s | emulator / floor | floor received /tick | floor router CPU s/sim s "
            "| emulator launcher CPU s/sim s |"
        )
        out += ["\nLockstep (the floor ticks when every floor robot's done is in):\n", head, "|---" * head.count(" | ") + "|---|"]
    for r in report.get("lockstep_rows", []):
        out.append(
            f"| {r['robots']} | {_range(r['floor_real_time_factor'], '.2f')} | {_range(r['emulator_real_time_factor'], '.2f')} "
            f"| {_f(r['floor_over_emulator_rtf'], '.2f')} | {_range(r['floor_cpu_per_sim_s'], '.4f')} "
            f"| {_range(r['emulator_cpu_per_sim_s'], '.4f')} | {_f(r['emulator_over_floor'], '.2f')} "
            f"| {r['floor_received_per_tick']:.1f} | {r['floor_router_cpu_per_sim_s']:.3f} | {r['emulator_launcher_cpu_per_sim_s']:.3f} |"
        )
    for p in (report["parts"], report.get("lockstep_parts")):
        if p is not None:
            out += _parts_table(p)
    out.append("\n" + footer(report))
    return "\n".join(out)


def _parts_table(p: dict[str, Any]) -> list[str]:
    clock = "real time" if p["clock"] == "realtime" else p["clock"]
    out = [f"\nA robot process at {p['robots']} robots in {clock}, CPU s per sim s by part ({p['profiles']} profiled):\n"]
    out += ["| part | CPU s/sim s | share |", "|---|---|---|"]
    tot = p["sum_cpu_per_sim_s"]
    for k, v in p["cpu_per_sim_s"].items():
        out.append(f"| {k} | {_f(v, '.4f')} | {_f(ratio(v, tot) * 100, '.0f')} % |")
    out.append(f"| all | {tot:.4f} | 100 % |")
    out.append(f"| the floor | {p['floor_cpu_per_sim_s']:.4f} | {_f(ratio(p['floor_cpu_per_sim_s'], tot) * 100, '.0f')} % |")
    return out


if __name__ == "__main__":  # one floor run, in a fresh interpreter (see floor())
    _n, _d, _tmp, _out, _clock = sys.argv[1:6]
    Path(_out).write_text(json.dumps(run_floor(int(_n), float(_d), Path(_tmp), _clock)))
