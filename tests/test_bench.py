"""``fleet bench``: every benchmark at its smallest size, through the command line, with its
JSON report checked for shape and for ratios computed from the numbers it measured (never
for the timings themselves). The multi-process ones must leave no process behind."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

from fleet.bench import runtime
from fleet.cli import main

approx = pytest.approx


def _ours_running(marker: str) -> list[int]:
    """PIDs of live processes whose command line names ``marker`` (a run directory prefix)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if (d / "stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                continue
            if marker.encode() in (d / "cmdline").read_bytes():
                out.append(int(d.name))
        except (OSError, IndexError):
            pass
    return out


@pytest.fixture
def bench(tmp_path, monkeypatch):
    """Run ``fleet bench ARGS --json FILE``; its report. The benchmarks' temporary directories
    (where every launcher runs) go under ``tmp_path``, so stray processes can be found."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(work))

    def run(*argv: str) -> dict[str, Any]:
        out = tmp_path / f"{argv[0]}-{len(list(tmp_path.glob('*.json')))}.json"
        assert main(["bench", *argv, "--json", str(out)]) == 0
        return json.loads(out.read_text())

    yield run
    assert _ours_running(str(work)) == []


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> dict[str, Any]:
    """``fleet bench --quick --json FILE`` once for the module: every benchmark at tiny sizes
    (fleet.cli.bench.QUICK), one report; no process of it may be left behind."""
    tmp = tmp_path_factory.mktemp("quick")
    work = tmp / "work"
    work.mkdir()
    saved, tempfile.tempdir = tempfile.tempdir, str(work)
    try:
        out = tmp / "quick.json"
        assert main(["bench", "--quick", "--json", str(out)]) == 0
    finally:
        tempfile.tempdir = saved
    assert _ours_running(str(work)) == []
    return json.loads(out.read_text())


def test_inproc(quick):
    r = quick["reports"]["inproc"]  # sizes 3, 6; one repeat of 1 s
    assert r["benchmark"] == "inproc" and r["base_robots"] == 3
    assert [x["robots"] for x in r["rows"]] == [3, 6]
    base = r["rows"][0]
    for x in r["rows"]:
        assert len(x["wall_s"]) == len(x["cpu_s"]) == 1 and x["ticks"] == 20
        assert x["median_wall_s"] == statistics.median(x["wall_s"])
        assert x["median_cpu_s"] == statistics.median(x["cpu_s"])
        assert x["robot_ticks_per_cpu_s"] == approx(x["robots"] * x["ticks"] / x["median_cpu_s"])
        assert x["real_time_factor_cpu"] == approx(x["sim_s"] / x["median_cpu_s"])
        assert x["per_robot_cost_vs_base"] == approx((x["median_cpu_s"] / x["robots"]) / (base["median_cpu_s"] / base["robots"]))
    assert base["per_robot_cost_vs_base"] == approx(1.0)


def test_recorder(quick):
    r = quick["reports"]["recorder"]  # 3 robots, 0.5 s recorded at 10 Hz, 500 ticks replayed for the memory
    assert r["benchmark"] == "recorder" and r["peak_rss_mb"] > 0
    (x,) = r["rows"]
    assert x["robots"] == 3 and x["ticks"] == 5 and x["ticks_logged"] == x["mem_ticks"] == 500 and x["warm_tick"] == 250
    assert x["wall_ms"] == approx(x["wall_s"] / x["ticks"] * 1e3)
    assert x["cpu_ms"] == approx(x["cpu_s"] / x["ticks"] * 1e3)
    assert x["budget_pct"] == approx(x["wall_ms"] / (r["params"]["tick_s"] * 1e3) * 100)
    assert x["kb_per_tick"] == approx(x["file_bytes"] / 1024 / x["ticks_logged"])
    assert x["growth_mb_per_1000"] == approx((x["rss_end_mb"] - x["rss_warm_mb"]) / (x["mem_ticks"] - x["warm_tick"]) * 1000)
    assert x["p50_ms"] <= x["p99_ms"]


def test_scale_both_clocks_and_equivalence(quick):
    r = quick["reports"]["scale"]  # 3 robots, 1 s, both clocks, the equivalence checked first
    assert r["benchmark"] == "scale"
    e = r["equivalence"]
    assert e["identical"] is True and e["zenoh_sha256"] == e["inproc_sha256"]
    assert [(x["clock"], x["robots"]) for x in r["rows"]] == [("lockstep", 3), ("realtime", 3)]
    for x in r["rows"]:
        assert x["ticks_completed"] == 20 and x["robots_crashed"] == 0
        assert x["processes_total"] == x["processes"] + 1
        assert x["robot_cpu_per_sim_s"] == approx(x["cpu_s_robot_mean"] / x["duration_s"])
        assert x["robot_busy_share"] == approx(x["compute_s_robot_mean"] / x["wall_s"])
        assert x["launcher_cpu_per_sim_s"] == approx(x["cpu_s_launcher_run"] / x["duration_s"])
        assert 0 <= x["deadline_miss_rate"] <= 1
        # whether the run was still the scenario: 3 robots apart, their cameras heard
        assert x["collisions_robot_robot"] == 0 and 0 <= x["dead_reckoning_fraction"] < 0.5
    assert r["stray_processes"] == 0
    assert "| ticks on dead reckoning | robot-robot contacts |" in runtime.render(r)


def test_fanout(quick):
    r = quick["reports"]["fanout"]  # 3 robots, 0.5 s, 8 m cells
    (x,) = r["rows"]
    c, a = x["cells"], x["no_cells"]
    assert (c["cell_m"], a["cell_m"]) == (8.0, 0.0)
    assert (
        x["received_cells"] == c["sims_received_per_robot_tick"] and x["received_no_cells"] == a["sims_received_per_robot_tick"]
    )
    assert x["received_ratio"] == approx(x["received_cells"] / x["received_no_cells"])
    assert x["in_range_per_robot_tick"] == approx((c["radio_delivered"] + c["radio_dropped_loss"]) / (c["ticks_completed"] * 3))
    assert x["cell_changes_per_robot_s"] == approx(c["cell_changes_per_robot"] / c["duration_s"])
    assert (x["rtf_cells"], x["rtf_no_cells"]) == (c["real_time_factor"], a["real_time_factor"])
    assert x["robot_cpu_per_sim_s_cells"] == approx(c["cpu_s_robot_mean"] / c["duration_s"])
    assert x["same_trajectory"] is True and c["trajectory_sha256"] == a["trajectory_sha256"]
    assert r["stray_processes"] == 0


@pytest.mark.slow
def test_claims_and_render_from_json(bench, tmp_path, capsys):
    r = bench("claims", "--rows", "testbed", "--seeds", "0")
    assert r["params"] == {"rows": ["testbed"], "seeds": [0], "duration_s": None}
    (rs,) = r["results"].values()
    (w,) = r["rows"]
    (m,) = rs
    assert w["row"] == "testbed" and w["seeds"] == 1
    assert w["collisions_robot_robot"] == m["collisions_robot_robot"]
    assert w["min_robot_distance_m"] == m["min_robot_distance_m"]
    assert w["max_tracking_error_m"] == m["max_tracking_error_m"]
    assert w["speed_mismatch_pct"] == approx(m["final_speed_mismatch_mps"] / m["target_speed_mps"] * 100)
    saved = next(tmp_path.glob("claims-*.json"))
    capsys.readouterr()
    again = bench("claims", "--from-json", str(saved))
    assert again["rows"] == r["rows"] and again["params"] == r["params"]
    assert "testbed (Section 4.5)" in capsys.readouterr().out


def _machine_ok(m: dict[str, Any]) -> bool:
    return m["cpus"] >= 1 and len(m["load_avg"]) == 3 and all(x >= 0 for x in m["load_avg"]) and _spread_ok(m["reference_ms"])


def _spread_ok(x: dict[str, Any]) -> bool:
    v = x["values"]
    return bool(v) and x["median"] == statistics.median(v) and x["min"] == min(v) and x["max"] == max(v)


def test_quick_runs_every_benchmark_and_its_ratios_come_from_its_numbers(quick):
    """``fleet bench --quick --json FILE``: every benchmark at tiny sizes, one report; the
    shape of each, and every ratio recomputed from the measured numbers beside it (no timing
    is asserted)."""
    from fleet.cli.bench import QUICK

    q = quick
    assert q["benchmark"] == "quick" and _machine_ok(q["machine"]) and _machine_ok(q["machine_at_start"])
    r = q["reports"]
    assert sorted(r) == sorted(name for name, _, _ in QUICK)
    for name, x in r.items():
        assert x["benchmark"] == name and x["command"].startswith("fleet bench ") and _machine_ok(x["machine"]), name

    fl = r["floor"]
    for row in fl["rows"]:
        f, e = row["floor_cpu_per_sim_s"], row["emulator_cpu_per_sim_s"]
        assert _spread_ok(f) and _spread_ok(e) and f["median"] > 0 and e["median"] > 0
        assert f["values"] == [statistics.fmean(run["cpu_per_sim_s"]) for run in row["runs"]["floor"]]
        assert len(row["runs"]["floor"][0]["cpu_per_sim_s"]) == row["robots"]
        assert row["emulator_over_floor"] == approx(e["median"] / f["median"])
    assert [row["robots"] for row in fl["lockstep_rows"]] == [row["robots"] for row in fl["rows"]]
    for row in fl["lockstep_rows"]:  # the lockstep floor: every tick completed, its RTF from its own wall time
        fr, er = row["floor_real_time_factor"], row["emulator_real_time_factor"]
        assert _spread_ok(fr) and _spread_ok(er)
        for run in row["runs"]["floor"]:
            assert run["clock"] == "lockstep" and len(run["cpu_per_sim_s"]) == row["robots"]
            assert run["real_time_factor"] == approx(run["sim_s"] / run["wall_s"]) and run["received_per_tick"] > 0
        assert fr["values"] == [run["real_time_factor"] for run in row["runs"]["floor"]]
        assert row["floor_over_emulator_rtf"] == approx(fr["median"] / er["median"])
        f, e = row["floor_cpu_per_sim_s"], row["emulator_cpu_per_sim_s"]
        assert f["median"] > 0 and row["emulator_over_floor"] == approx(e["median"] / f["median"])
    for p, rows, clock in ((fl["parts"], fl["rows"], "realtime"), (fl["lockstep_parts"], fl["lockstep_rows"], "lockstep")):
        assert (
            p["clock"] == clock
            and p["profiles"] >= 1
            and set(p["cpu_per_sim_s"])
            == {
                "control",
                "decode/encode",
                "signing",
                "zenoh calls",
                "compiled receiving",
                "runtime rest",
                "zenoh threads",
            }
        )
        assert sum(p["shares_of_python_thread"].values()) == approx(1.0)
        control = p["shares_of_python_thread"]["control"] * p["python_thread_cpu_per_sim_s"]
        assert p["cpu_per_sim_s"]["control"] == approx(control)
        assert p["cpu_per_sim_s"]["zenoh threads"] == p["zenoh_threads_cpu_per_sim_s"]
        assert p["sum_cpu_per_sim_s"] == approx(sum(p["cpu_per_sim_s"].values()))
        assert p["above_floor_cpu_per_sim_s"] == approx(p["sum_cpu_per_sim_s"] - p["floor_cpu_per_sim_s"])
        assert p["floor_cpu_per_sim_s"] == rows[-1]["floor_cpu_per_sim_s"]["median"]

    la = r["latency"]
    for mode in ("raw", "raw_polled", "emulator"):
        assert _spread_ok(la["one_way_us"][mode]) and la["one_way_us"][mode]["median"] > 0
    assert la["ratio_emulator_over_raw"] == approx(la["one_way_us"]["emulator"]["median"] / la["one_way_us"]["raw"]["median"])
    assert la["ratio_emulator_over_raw_polled"] == approx(
        la["one_way_us"]["emulator"]["median"] / la["one_way_us"]["raw_polled"]["median"]
    )

    for row in r["overhead"]["rows"]:
        z, i = row["zenoh_wall_s"], row["inproc_wall_s"]
        assert _spread_ok(z) and _spread_ok(i) and row["same_trajectory"]
        assert row["ratio_zenoh_over_inproc"] == approx(z["median"] / i["median"])

    for row in r["scale"]["rows"]:
        assert row["robot_cpu_per_sim_s"] == approx(row["cpu_s_robot_mean"] / row["duration_s"])
    base = r["inproc"]["rows"][0]
    for row in r["inproc"]["rows"]:
        cost = row["median_cpu_s"] / row["robots"] / (base["median_cpu_s"] / base["robots"])
        assert row["per_robot_cost_vs_base"] == approx(cost)
    for row in r["fanout"]["rows"]:
        assert row["received_ratio"] == approx(row["received_cells"] / row["received_no_cells"])


@pytest.mark.parametrize("sub", ["inproc", "scale", "runtime", "floor", "latency", "overhead", "fanout", "recorder", "claims"])
def test_help(sub, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", sub, "--help"])
    assert exc.value.code == 0 and "--json FILE" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [
        ["scale", "--clocks", "sundial"],
        ["inproc", "--repeats", "0"],
        ["claims", "--rows", "nope"],
        ["fanout", "--sizes", "2,x"],
        ["recorder", "--duration-s", "0"],
        ["scale", "--services-nice", "0,20"],
        ["scale", "--services-nice", "5,5"],
        ["floor", "--sizes", "0"],
        ["floor", "--clocks", "lockstep,lockstep"],
        ["latency", "--pings", "3"],
        ["overhead", "--repeats", "x"],
        ["inproc", "--json", "{a_file}/report.json"],  # refused before minutes of measuring
        ["--quick", "--json", "{a_file}/report.json"],
        [],
    ],
)
def test_bad_options_are_one_line_usage_errors(argv, capsys, tmp_path):
    (tmp_path / "f").write_text("")
    argv = [a.format(a_file=tmp_path / "f") for a in argv]
    assert main(["bench", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def test_scale_rows_are_the_median_run_and_ratios_come_from_them():
    from fleet.bench import runtime as rt

    def run(rtf, cpu, onboard="c"):
        return {"clock": "realtime", "robots": 5, "onboard": onboard, "real_time_factor": rtf, "robot_cpu_per_sim_s": cpu}

    med = rt._median_row([run(0.9, 0.02), run(0.5, 0.04), run(0.7, 0.03)])
    assert (med["real_time_factor"], med["robot_cpu_per_sim_s"]) == (0.7, 0.03)  # one measured run, whole
    assert med["real_time_factor_range"] == [0.5, 0.9] and med["robot_cpu_per_sim_s_range"] == [0.02, 0.04]
    assert rt._median_row([run(0.9, 0.02), run(0.5, 0.04)])["real_time_factor"] == 0.5  # the lower middle
    cut = {**run(0.3, 0.06), "cut_short": True}  # some robots' data lost: its RTF is not the fleet's
    med = rt._median_row([run(0.9, 0.02), cut, run(0.7, 0.03)])
    assert med["real_time_factor"] == 0.7 and med["cut_short_runs"] == 1 and med["real_time_factor_range"] == [0.3, 0.9]
    assert rt._median_row([cut])["real_time_factor"] == 0.3  # none whole: the runs there are
    rows = [rt._median_row([run(0.8, 0.02)]), rt._median_row([run(0.4, 0.05, "python")])]
    (r,) = rt._ratios(rows, [rt.variant("c", "auto"), rt.variant("python", "auto")])
    assert r["rtf_ratio"] == approx(2.0) and r["robot_cpu_ratio"] == approx(2.5)
    assert rt._ratios(rows, [rt.variant("auto", "auto")]) == []
    rows = [rt._median_row([{**run(0.9, 0.02), "services_nice": v}]) for v in ("0", "5")]  # one more axis
    (r,) = rt._ratios(rows, [rt.variant("c", "auto", "0"), rt.variant("c", "auto", "5")])
    assert r["rtf_ratio"] == approx(1.0) and rt.variant("c", "auto", "5") != rt.variant("c", "auto")


def test_an_environment_that_chooses_what_cannot_be_is_a_one_line_error(monkeypatch, capsys):
    from fleet.runtime.host import SERVICES_NICE_ENV

    for value in ("x", "-1", "20", " 5"):
        monkeypatch.setenv(SERVICES_NICE_ENV, value)
        assert main(["bench", "--help"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {SERVICES_NICE_ENV}=") and err.count("\n") == 1


def test_cpu_parts_are_the_steady_windows_differences_per_sim_second():
    from fleet.bench import threads

    def snap(t, c):  # robots 11 and 12 (a Python and a Zenoh thread each), the launcher's router
        return t, {
            (11, 11): ("robot", "python", 1.0 * c),
            (11, 13): ("robot", "zenoh", 0.5 * c),
            (12, 12): ("robot", "python", 3.0 * c),
            (12, 14): ("robot", "zenoh", 0.5 * c),
            (1, 2): ("launcher", "zenoh", 2.0 * c),
        }

    samples = [snap(t, t) for t in (100.0, 101.0, 102.0, 103.0, 104.0, 105.0, 110.0)]
    samples[3][1][(12, 15)] = ("robot", "python", 50.0)  # a thread born inside the window: left out
    # tick 0 at 100 s, 10 s of wall: the window is 102..109 s, its samples 102..105 s; RTF 0.5
    p = threads.parts(samples, 100.0, 10.0, 0.5)
    assert p["window_sim_s"] == approx(1.5)
    assert p["robot python"] == approx((1.0 + 3.0) * 3 / 1.5 / 2)  # per robot
    assert p["robot zenoh"] == approx(0.5 * 3 / 1.5)
    assert p["launcher zenoh"] == approx(2.0 * 3 / 1.5)
    assert p["total"] == approx((1.0 + 0.5 + 3.0 + 0.5 + 2.0) * 3 / 1.5)
    assert threads.parts(samples[:3], 100.0, 10.0, 0.5) == {}  # one sample inside: nothing to say


def test_cpu_parts_find_roles_and_thread_kinds_in_a_process_tree():
    """A stand-in launcher with a child named as a robot node is (``fleet:robot7``), whose
    busy main thread and busy thread named as Zenoh's (``app-0``) are told apart."""
    from fleet.bench import threads

    child = (
        "import ctypes, threading, time\n"
        "name = lambda n: ctypes.CDLL(None).prctl(15, n, 0, 0, 0)\n"
        "name(b'fleet:robot7')\n"
        "def spin():\n"
        "    name(b'app-0'); t = time.thread_time() + 0.3\n"
        "    while time.thread_time() < t: pass\n"
        "    time.sleep(60)\n"
        "threading.Thread(target=spin, daemon=True).start()\n"
        "t = time.thread_time() + 0.3\n"
        "while time.thread_time() < t: pass\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", f"import subprocess, sys; subprocess.run([sys.executable, '-c', {child!r}])"]
    )
    try:
        got: dict[tuple[str, str], float] = {}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (
            got.get(("robot", "python"), 0) >= 0.25 and got.get(("robot", "zenoh"), 0) >= 0.25
        ):
            time.sleep(0.2)
            got = {}
            for role, kind, cpu in threads.sample(parent.pid).values():
                got[(role, kind)] = got.get((role, kind), 0.0) + cpu
        assert got[("robot", "python")] >= 0.25 and got[("robot", "zenoh")] >= 0.25, got  # 0.3 s each, in 10 ms ticks
        assert ("launcher", "python") in got
    finally:
        for pid in [*threads._children(parent.pid), parent.pid]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        parent.wait()
