"""Faults on a schedule (fleet.scenario.faults): specs, scenario tables, bad schedules, and
what each fault does to an in-process lockstep run."""

from __future__ import annotations

import numpy as np
import pytest

from fleet import scenario as sc
from fleet.analysis import metrics
from fleet.cli import main
from fleet.runtime import inproc
from fleet.scenario import faults
from fleet.scenario.schema import FaultSpec
from fleet.wire import messages as m

BASE = sc.load("ch4-flock-30")
SMALL = BASE.replace(run={"robots": 8, "duration_s": 6.0})
TICK_S = BASE.run.tick_s


def with_faults(s: sc.Scenario, *specs: str) -> sc.Scenario:
    return s.replace(faults=[sc.to_dict(faults.parse(x)) for x in specs])


# ----------------------------------------------------------------------------- specs


@pytest.mark.parametrize(
    "spec, want",
    [
        ("kill:robot-3@10s", FaultSpec("kill", 10.0, -1.0, robot=3)),
        ("restart:robot/3@15", FaultSpec("restart", 15.0, -1.0, robot=3)),
        ("freeze:robot-5@12s-14s", FaultSpec("freeze", 12.0, 14.0, robot=5)),
        ("partition:0-9|10-29@30s-40s", FaultSpec("partition", 30.0, 40.0, groups=("0-9", "10-29"))),
        ("positioning-off@20s-25s", FaultSpec("positioning-off", 20.0, 25.0)),
        ("camera-off:2@20s-25s", FaultSpec("camera-off", 20.0, 25.0, camera=2)),
        ("camera-off@1500ms-2s", FaultSpec("camera-off", 1.5, 2.0, camera=-1)),
        ("link:3-7@10s-20s", FaultSpec("link", 10.0, 20.0, link=(3, 7))),
    ],
)
def test_specs_parse_to_scenario_tables_and_back(spec, want):
    got = faults.parse(spec)
    assert got == want
    assert faults.parse(faults.describe(got)) == got


def test_seconds_round_to_ticks_and_a_kill_lasts_until_the_restart():
    s = with_faults(BASE, "kill:robot-3@10.01s", "restart:robot-3@15.03s", "freeze:robot-5@12.024s-14s")
    sched = faults.schedule(s)
    kill = next(f for f in sched.faults if f.kind == "kill")
    assert (kill.start, kill.end) == (200, 301)  # 10.01 / 0.05 = 200.2 -> 200; restart at 300.6 -> 301
    assert sched.robot_down(3, 199) is None and sched.robot_down(3, 200) == "killed" and sched.robot_down(3, 301) is None
    assert sched.restarts(3, 301) and not sched.restarts(3, 300)
    assert [k for k in range(1200) if sched.robot_down(5, k) == "frozen"] == list(range(240, 280))


def test_partition_and_link_block_both_directions_only_inside_their_window():
    sched = faults.schedule(with_faults(BASE, "partition:0-9|10-19@30s-40s", "link:3-7@10s-20s"))
    k = 700  # 35 s
    assert sched.blocked(2, 12, k) and sched.blocked(12, 2, k)
    assert not sched.blocked(2, 5, k) and not sched.blocked(12, 15, k)
    assert not sched.blocked(2, 25, k) and not sched.blocked(25, 2, k)  # robot 25 is in no group: hears all
    assert not sched.blocked(2, 12, 800)  # 40 s: over
    assert sched.blocked(3, 7, 200) and sched.blocked(7, 3, 399) and not sched.blocked(7, 3, 400)
    assert not sched.blocked(3, 8, 300)


@pytest.mark.parametrize(
    "specs, message",
    [
        (["kill:robot-30@10s"], "no robot 30"),
        (["freeze:robot-2@14s-12s"], "the end is not after the start"),
        (["link:3-40@1s-2s"], "no robot 40"),
        (["partition:0-9|5-20@1s-2s"], "in two groups"),
        (["partition:0-29@1s-2s"], "at least two groups"),
        (["link:3-7@10s-20s", "link:7-3@15s-25s"], "overlap"),
        (["positioning-off@1s-5s", "positioning-off@4s-6s"], "overlap"),
        (["camera-off@1s-5s", "camera-off:0@4s-6s"], "overlap"),
        (["kill:robot-1@5s", "kill:robot-1@8s"], "dead already"),
        (["kill:robot-1@5s", "freeze:robot-1@6s-7s"], "dead then"),
        (["freeze:robot-1@5s-9s", "kill:robot-1@6s"], "frozen then"),
        (["kill:robot-1@5s", "restart:robot-1@5s"], "killed at that tick"),
        (["kill:robot-1@5s-6s"], "an instant"),
        (["kill:robot-1@60s"], "after the run's end"),
        (["freeze:robot-1@5s-5.01s"], "shorter than one tick"),
        (["camera-off:3@1s-2s"], "no camera 3"),
    ],
)
def test_bad_schedules_are_one_line_scenario_errors(specs, message):
    with pytest.raises(sc.ScenarioError, match=message) as exc:
        with_faults(BASE, *specs)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("spec", ["kill@10s", "kill:robot-x@1s", "explode:robot-1@1s", "link:3@1s-2s", "positioning-off:2@1s"])
def test_bad_specs_are_one_line_errors(spec):
    with pytest.raises(faults.FaultError):
        faults.parse(spec)


@pytest.mark.parametrize("spec", ["kill:robot-99@1s", "freeze:robot-1@3s-2s", "bogus@1s", "kill:robot-1"])
def test_the_command_line_refuses_bad_faults_with_exit_2(spec, capsys, tmp_path):
    args = ["run", "ch4-flock-30", "--transport", "inproc", "--no-record", "--out", str(tmp_path / "r"), "--fault", spec]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: fault") and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_faults_in_a_scenario_file_are_strict_tables(tmp_path):
    good = tmp_path / "f.toml"
    good.write_text(
        'extends = "ch4-flock-30"\n[[faults]]\nkind = "partition"\ngroups = ["0-14", "15-29"]\nstart_s = 30.0\nend_s = 40.0\n'
        '[[faults]]\nkind = "kill"\nrobot = 3\nstart_s = 10.0\n'
    )
    s = sc.load(str(good))
    assert [faults.describe(f) for f in s.faults] == ["partition:0-14|15-29@30s-40s", "kill:robot-3@10s"]
    bad = tmp_path / "g.toml"
    bad.write_text('extends = "ch4-flock-30"\n[[faults]]\nkind = "kill"\nrobot = 3\nat_s = 10.0\n')
    with pytest.raises(sc.ScenarioError, match="unknown key 'at_s'"):
        sc.load(str(bad))


# ----------------------------------------------------------------------------- in process


def test_kill_leaves_nan_rows_and_restart_starts_from_the_true_pose():
    s = with_faults(SMALL, "kill:robot-3@2s", "restart:robot-3@4s")
    rec, _ = inproc.run(s, 0)
    k_kill, k_restart = 40, 80
    assert np.isfinite(rec.truth[: k_kill + 1, 3]).all()  # its last truth is of tick 40, sent in tick 39
    assert np.isnan(rec.truth[k_kill + 1 : k_restart + 1, 3]).all()
    assert np.isfinite(rec.truth[k_restart + 1 :, 3]).all()
    # it rejoins where it stopped, at rest; estimate and simulator start at that pose
    x, y, th = rec.truth[k_kill, 3, :3]
    assert np.hypot(*(rec.truth[k_restart + 1, 3, :2] - (x, y))) < 0.01
    one_tick = SMALL.flocking.speed_max_mps * TICK_S + 1e-6  # the simulator drives one tick from there
    assert np.hypot(*(rec.sim[k_restart + 1, 3, :2] - (x, y))) <= one_tick
    assert np.hypot(*(rec.est[k_restart + 1, 3, :2] - (x, y))) < 0.02
    others = [i for i in range(8) if i != 3]
    assert np.isfinite(rec.truth[:, others]).all()
    # a fresh process: its radio counters start again (it sent only after its restart)
    every = round(s.radio.period_s / TICK_S)
    assert rec.stats[3].sent == sum(1 for k in range(k_restart, s.ticks) if (k + 1) % every == 0)


def test_freeze_stops_a_robot_for_its_window_then_it_carries_on():
    s = with_faults(SMALL, "freeze:robot-5@2s-3s")
    rec, _ = inproc.run(s, 0)
    assert np.isnan(rec.truth[41:61, 5]).all()
    assert np.isfinite(rec.truth[61:, 5]).all()
    # it carries on where it was: its first pose after the freeze is one tick's drive from its last
    assert np.hypot(*(rec.truth[61, 5, :2] - rec.truth[40, 5, :2])) < 2 * SMALL.flocking.speed_max_mps * TICK_S


def test_partition_drops_only_across_groups_and_runs_are_bit_identical():
    s = with_faults(SMALL, "partition:0-3|4-7@1s-4s")
    a, _ = inproc.run(s, 0)
    b, _ = inproc.run(s, 0)
    plain, _ = inproc.run(SMALL, 0)
    assert a.sha256() == b.sha256() != plain.sha256()
    drops = sum(st.dropped_fault for st in a.stats.values())
    assert drops > 0 and sum(st.dropped_fault for st in plain.stats.values()) == 0
    # the groups heard each other before and after, not during: deliveries fall by the drops
    assert sum(st.delivered for st in a.stats.values()) < sum(st.delivered for st in plain.stats.values())


def test_camera_and_positioning_off_age_the_fixes():
    plain, _ = inproc.run(SMALL, 0)
    for spec in ("camera-off:0@2s-4s", "positioning-off@2s-4s"):
        rec, _ = inproc.run(with_faults(SMALL, spec), 0)
        # no fix captured in [2, 4) s: at 4 s the newest fix is about 2 s old (plus the latency)
        assert np.nanmin(rec.fix_age[80]) > 1.9 > np.nanmax(plain.fix_age[80])
        assert np.nanmax(rec.fix_age[120]) < 1.0  # fixes again


def test_faults_are_in_the_summary():
    from fleet.analysis import summary

    s = with_faults(SMALL, "kill:robot-3@2s", "link:1-2@1s-2s")
    rec, wall = inproc.run(s, 0)
    summ = summary.summary(rec, transport="inproc", clock="lockstep", seed=0, wall_s=wall)
    assert summ["faults"] == ["link:1-2@1s-2s (tick 20)", "kill:robot-3@2s (tick 40)"]
    assert summ["robots_alive_at_end"] == 7


def test_faults_are_in_the_recordings_events(tmp_path):
    from fleet.cli.run import record_inproc
    from fleet.recording.sink import RerunSink

    s = with_faults(SMALL.replace(run={"duration_s": 3.0}), "kill:robot-3@1s", "link:1-2@0.5s-2s")
    sink = RerunSink(s, rrd_path=tmp_path / "recording.rrd", seed=0)
    logged: list[tuple[int, str]] = []
    log = sink._views.events
    sink._views.events = lambda events: (logged.append((sink.last_tick, "; ".join(events))), log(events))  # type: ignore[method-assign]
    try:
        record_inproc(s, 0, sink)
    finally:
        sink.close(1.0)
    text = [(k, e) for k, e in logged if "fault" in e]
    # logged while observing the tick k the fault begins (last_tick: k; the log's time (k + 1) tick_s)
    assert text == [
        (10, "fault begins: link:1-2@0.5s-2s"),
        (20, "fault begins: kill:robot-3@1s; robot 3 sent no truth (stopped or crashed)"),
        (40, "fault ends: link:1-2@0.5s-2s"),
    ]


def test_no_faults_no_change():
    """A scenario without faults runs as before (the pinned hashes are in test_claims)."""
    assert faults.schedule(SMALL).faults == ()
    assert metrics.compute(inproc.run(SMALL, 0)[0])["radio_dropped_fault"] == 0


def test_live_faults_equal_the_same_faults_on_a_schedule():
    """``fleet fault`` sends a FaultCommand that acts from the tick it arrives: the same run
    as the scheduled fault at that tick."""
    cmd = lambda text, d=-1.0: faults.command(faults.parse_live(text), d)  # noqa: E731
    live = {20: [cmd("partition:0-3|4-7", 2.0)], 40: [cmd("kill:robot-3")], 80: [cmd("restart:robot-3")]}
    got, _ = inproc.run(SMALL, 0, inject=live)
    want, _ = inproc.run(with_faults(SMALL, "partition:0-3|4-7@1s-3s", "kill:robot-3@2s", "restart:robot-3@4s"), 0)
    assert got.sha256() == want.sha256() != inproc.run(SMALL, 0)[0].sha256()
    # a command naming no fault of the run is ignored
    bad = {10: [m.FaultCommand(99), m.FaultCommand(faults.KINDS.index("kill"), robot=40)]}
    assert inproc.run(SMALL, 0, inject=bad)[0].sha256() == inproc.run(SMALL, 0)[0].sha256()


def test_a_live_link_override_cuts_one_link_as_a_link_fault_does():
    """``fleet impair --link 3-7 --loss 1`` (a LinkImpair), applied from the tick after the
    fault's first one (the radio decides on reception, the fault on the sending tick)."""
    live = {21: [m.LinkImpair(3, 7, 1.0)], 61: [m.LinkImpair(3, 7, -1.0, -1.0)]}
    got, _ = inproc.run(SMALL, 0, inject=live)
    want, _ = inproc.run(with_faults(SMALL, "link:3-7@1s-3s"), 0)
    assert got.sha256() == want.sha256()
    assert sum(st.dropped_loss for st in got.stats.values()) == sum(st.dropped_fault for st in want.stats.values()) > 0


def test_fleet_fault_refuses_a_bad_spec_with_exit_2(capsys):
    assert main(["fault", "explode:robot-1"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def _telemetry(s: sc.Scenario) -> tuple[dict[int, list[m.Telemetry]], object]:
    got: dict[int, list[m.Telemetry]] = {}

    def tap(k: int, sent: list[m.Message]) -> None:
        for msg in sent:
            if isinstance(msg, m.Telemetry):
                got.setdefault(msg.robot_id, []).append(msg)

    rec, _ = inproc.run(s, 0, on_tick=tap)
    return got, rec


def test_each_robot_says_how_many_neighbours_are_stale_and_how_many_it_forgot():
    """Telemetry (and the Rerun view per_robot/neighbours): neighbours in use, of those with a
    state older than two radio periods, and those forgotten so far (radio.neighbour_timeout_s).
    A perfect radio leaves none stale; 300 ms of latency (three periods) makes every one
    stale, and at 600 ms (past the 0.5 s timeout) every state is forgotten on arrival."""
    base = SMALL.replace(run={"duration_s": 4.0})
    later = round(2.0 / TICK_S)  # the first states have arrived
    clean, rec = _telemetry(base)
    assert all(x.stale_neighbours == 0 for xs in clean.values() for x in xs[later:] if x.neighbours > 0)
    assert sum(x.neighbours for xs in clean.values() for x in xs[later:]) > 0
    for i, xs in clean.items():  # the counter is the radio's: the final report says the same
        assert xs[-1].forgotten_neighbours == rec.stats[i].forgotten
    slow, _ = _telemetry(base.replace(radio={"latency_ms": 300.0}))
    in_use = [(x.neighbours, x.stale_neighbours) for xs in slow.values() for x in xs[later:]]
    assert sum(n for n, _ in in_use) > 0 and all(st == n for n, st in in_use)
    late, rec = _telemetry(base.replace(radio={"latency_ms": 600.0}))
    assert all(x.neighbours == 0 for xs in late.values() for x in xs)
    assert sum(xs[-1].forgotten_neighbours for xs in late.values()) > 0


# ----------------------------------------------------------------------------- over Zenoh

PROCESS_FAULTS = (
    "kill:robot-2@1s",
    "restart:robot-2@2.5s",
    "freeze:robot-4@1s-1.5s",
    "partition:0-2|3-5@1.5s-3s",
    "link:0-1@0.5s-2s",
    "camera-off:0@2s-3s",
    "positioning-off@3.5s-4s",
)


@pytest.mark.slow
def test_lockstep_fault_runs_equal_the_in_process_run(tmp_path):
    """Acceptance: one process per node, every kind of fault on a schedule: the same trajectory
    as in process, run after run; the faults in the summary and on the progress line. The
    kill is a SIGKILL, the restart a fresh process that joins the barrier at its tick, the
    freeze a SIGSTOP: the clock drops the frozen robot after run.hang_timeout_s and takes it
    back when the freeze ends (SIGCONT)."""
    import json
    import subprocess

    from procs import LAUNCH, still_running

    s = with_faults(BASE.replace(run={"robots": 6, "duration_s": 5.0}), *PROCESS_FAULTS)
    want = inproc.run(s, 0)[0].sha256()
    args = ["ch4-flock-30", "--robots", "6", "--duration-s", "5", "--no-record", "--hang-timeout-s", "3"]
    args += [x for spec in PROCESS_FAULTS for x in ("--fault", spec)]
    shas = []
    for n in range(2):
        out = tmp_path / f"s{n}.json"
        with open(tmp_path / f"err{n}", "w") as err:
            proc = subprocess.Popen([*LAUNCH, *args, "--out", str(tmp_path / f"run{n}"), "--summary-json", str(out)], stderr=err)
            try:
                assert proc.wait(timeout=300) == 0, (tmp_path / f"err{n}").read_text()
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        summ = json.loads(out.read_text())
        shas.append(summ["trajectory_sha256"])
        assert len(summ["faults"]) == len(PROCESS_FAULTS) and summ["robots_crashed"] == 0
        assert summ["processes_restarted"] == 1 and summ["dropped_as_hung"] == 1
        log = (tmp_path / f"err{n}").read_text()
        assert "fault begins: kill:robot-2@1s" in log and "fault ends: partition:0-2|3-5@1.5s-3s" in log
        children = json.loads((tmp_path / f"run{n}" / "run.json").read_text())["children"]
        assert "robot/2 died (killed by the fault schedule at tick 20, exit code -9)" in log
        assert f"robot/2 restarted for tick 50: a fresh process (pid {children['robot/2']})" in log
        assert "robot/4 frozen at tick 20 (SIGSTOP" in log and "robot/4 resumed at tick 30 (SIGCONT)" in log
        assert "robot/4 sent no Done for tick 20 within 3 s (it is frozen by the fault schedule)" in log
        assert still_running(children.values(), 10.0) == []
    assert shas == [want, want]


@pytest.mark.slow
def test_a_kill_for_good_kills_the_process_and_the_run_is_the_in_process_one(tmp_path):
    import json
    import subprocess

    from procs import LAUNCH

    s = with_faults(BASE.replace(run={"robots": 4, "duration_s": 3.0}), "kill:robot-1@1s")
    want = inproc.run(s, 0)[0].sha256()
    out = tmp_path / "s.json"
    args = ["ch4-flock-30", "--robots", "4", "--duration-s", "3", "--no-record", "--fault", "kill:robot-1@1s"]
    with open(tmp_path / "err", "w") as err:
        proc = subprocess.Popen([*LAUNCH, *args, "--out", str(tmp_path / "run"), "--summary-json", str(out)], stderr=err)
        try:
            assert proc.wait(timeout=300) == 0, (tmp_path / "err").read_text()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    summ = json.loads(out.read_text())
    assert summ["trajectory_sha256"] == want
    assert summ["robots_crashed"] == 1 and summ["crashed_nodes"] == "robot/1"
    assert "killed by the fault schedule at tick 20" in (tmp_path / "err").read_text()


@pytest.mark.slow
def test_a_hung_process_is_dropped_and_taken_back_when_it_reports_again(tmp_path):
    """A robot process stopped from outside (SIGSTOP, no fault scheduled) misses
    run.hang_timeout_s: the lockstep clock goes on without it, says so, and takes it back
    when it reports again (SIGCONT) and has caught up; the run completes with every robot."""
    import json
    import os
    import signal
    import subprocess
    import time

    from procs import LAUNCH, still_running

    out, err_path = tmp_path / "s.json", tmp_path / "err"
    args = ["ch4-flock-30", "--robots", "3", "--duration-s", "600", "--no-record", "--hang-timeout-s", "3"]
    with open(err_path, "w") as err:
        proc = subprocess.Popen([*LAUNCH, *args, "--out", str(tmp_path / "run"), "--summary-json", str(out)], stderr=err)
    try:
        deadline = time.monotonic() + 120
        while "RTF" not in err_path.read_text() or not (tmp_path / "run" / "run.json").exists():
            assert time.monotonic() < deadline and proc.poll() is None, err_path.read_text()
            time.sleep(0.1)
        pid = json.loads((tmp_path / "run" / "run.json").read_text())["children"]["robot/1"]
        os.kill(pid, signal.SIGSTOP)
        while "robot/1 sent no Done" not in err_path.read_text():
            assert time.monotonic() < deadline and proc.poll() is None, err_path.read_text()
            time.sleep(0.1)
        time.sleep(1.0)  # the others go on meanwhile
        os.kill(pid, signal.SIGCONT)
        while "robot/1 caught up: back in the barrier" not in err_path.read_text():
            assert time.monotonic() < deadline and proc.poll() is None, err_path.read_text()
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 0, err_path.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    summ = json.loads(out.read_text())
    log = err_path.read_text()
    assert "(a hung process?): the clock goes on without it until it reports again" in log
    assert "robot/1 reported tick" in log and "back in the barrier once it has caught up" in log
    assert summ["dropped_as_hung"] == 1 and summ["robots_crashed"] == 0
    pids = json.loads((tmp_path / "run" / "run.json").read_text())["children"].values()
    assert still_running(pids, 10.0) == []


# ----------------------------------------------------------------------------- the envelope


@pytest.mark.slow
def test_impairment_envelope_small():
    """The envelope's corners (README, The impairment envelope) on 10 robots for 30 s: with a
    perfect radio every guarantee holds; at 70 % loss and 500 ms latency every state is stale
    on arrival, the simulators' barrier and the no-contact guarantee break."""
    over = lambda loss, lat: {"run": {"robots": 10, "duration_s": 30.0}, "radio": {"loss": loss, "latency_ms": lat}}  # noqa: E731
    clean, worst = inproc.sweep([("ch4-flock-30", over(0.0, 0.0), 0), ("ch4-flock-30", over(0.7, 500.0), 0)])
    f, d_e = BASE.flocking, BASE.design.d_e_m
    assert clean["collisions_robot_robot"] == clean["collisions_robot_target"] == 0
    assert clean["min_simulator_distance_m"] >= f.r_c_m and clean["max_tracking_error_m"] <= d_e
    assert clean["final_components"] == 1
    assert worst["min_simulator_distance_m"] < f.r_c_m
    assert worst["collisions_robot_robot"] >= 1
    assert worst["radio_forgotten"] > 100 * clean["radio_forgotten"]


def test_a_receiver_that_skipped_ticks_keeps_its_area_for_them():
    """A hung robot process skips the ticks it missed; the area of the tick it runs next is
    the one it stood in (not 'every cell', which would have it wait for states it never
    subscribed to)."""
    from fleet.sim.receiver import Receiver

    rx = Receiver(BASE.radio, TICK_S, 0, 0, 1.0, 2.0)
    for k in range(20):
        rx.follow(k, 1.0, 2.0)
    area = rx.area_for(20)
    rx.follow(29, 1.0, 2.0)  # ticks 21-28 skipped
    assert area is not None and rx.area_for(29) == area and rx.area_for(30) == area


def test_a_live_command_that_names_nothing_in_the_run_is_refused_with_the_reason():
    """``fleet fault kill:robot-999`` to a 3-robot run, a partition with ids beyond the fleet,
    ``fleet impair --link 0-99999``: the launcher says why and forwards nothing (every node
    would have ignored them, silently)."""
    from fleet.runtime.launcher import request_problem

    s = sc.load("ch4-flock-30").replace(run={"robots": 3, "duration_s": 5.0})
    known = "(the run has 3 robots: 0-2)"
    assert request_problem(faults.command(faults.parse_live("kill:robot-999")), s).endswith(f"no robot 999 {known}")
    assert request_problem(faults.command(faults.parse_live("partition:0-1|2-2000")), s).endswith(f"no robot 3 {known}")
    assert request_problem(m.LinkImpair(0, 99999, 1.0), s) == f"no robot 99999 {known}"
    assert request_problem(m.FaultCommand(99, -1, -1, -1, -1, -1.0, ()), s) == "no fault kind 99"
    for fine in (faults.command(faults.parse_live("kill:robot-2")), m.LinkImpair(0, 2, 1.0), m.Impair(range_m=1e6)):
        assert request_problem(fine, s) is None
