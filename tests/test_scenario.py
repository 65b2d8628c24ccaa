"""Scenarios: every built-in loads and passes its design checks; bad input is refused in one line."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from fleet import scenario as sc
from fleet.nodes import agent  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sc.builtin_names())
def test_builtin_scenarios_load_and_meet_the_design_conditions(name):
    s = sc.load(name)
    assert s.name == name and s.run.description
    d = sc.check_design(s)
    f = s.flocking
    # Section 4.3.2 / Theorem 4: ideal neighbours are real neighbours
    assert f.r_d_m <= f.r_i_m <= s.radio.range_m - 2 * s.design.d_e_m
    if s.run.vehicle == "agent":  # Chapter 3: (3.14) for the L1 agents, checked at load
        if s.agents.control == "l1":
            assert 0 < agent.l1_norm_bound(s) < 1
        return
    if s.run.vehicle == "uav":  # Chapter 2: the UAVs' own checks at load (fleet/nodes/uav.py)
        u = s.uavs
        assert u.estimator.velocity_bound_mps >= s.target.speed_mps + abs(s.target.speed_wave_mps)
        if u.law == "cooperative":
            assert len({v / r for v, r in zip(u.speeds_mps, u.desired_ranges_m)}) == 1  # Assumption 1
        return
    assert f.r_c_m - 2 * s.design.d_e_m >= 2 * s.arena.body_radius_m
    if s.inner.kind == "l1":
        assert d["l1_norm_v"] * s.design.lipschitz_v < 1 and d["l1_norm_w"] * s.design.lipschitz_w < 1


def test_expected_builtins_exist():
    assert {"ch4-flock-30", "ch4-turn-20", "ch4-naive-30", "ch4-ideal-30", "testbed"} <= set(sc.builtin_names())


def _write(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize(
    "text,fragment",
    [
        ('extends = "ch4-flock-30"\n[run]\nrobotz = 3\n', "unknown key 'robotz'"),
        ('extends = "ch4-flock-30"\n[nosuch]\nx = 1\n', "unknown key 'nosuch'"),
        ('extends = "ch4-flock-30"\n[run]\nrobots = "many"\n', "run.robots: expected an integer"),
        ('extends = "ch4-flock-30"\n[radio]\nloss = 1.5\n', "radio.loss"),
        ('extends = "ch4-flock-30"\n[flocking]\nr_c_m = 5.0\n', "r_c_m < r_d_m"),
        ('extends = "ch4-flock-30"\n[design]\nd_e_m = 1.0\n', "r_c - 2 d_e"),
        ('extends = "ch4-flock-30"\n[design]\nd_e_m = 1.2\n[flocking]\nr_c_m = 3.5\n', "r' <= r - 2 d_e"),
        ('extends = "ch4-flock-30"\n[design]\nlipschitz_v = 100.0\n', "violates (4.16)"),
        ('extends = "ch4-flock-30"\n[flocking]\nspeed_max_mps = 5.0\n', "exceeds the robot's speed limit"),
        ('extends = "ch4-flock-30"\n[inner]\nkind = "magic"\n', "inner.kind"),
        ("[run\n", "not valid TOML"),
        (
            'extends = "ch4-flock-30"\n[radio]\ncell_m = 0.5\n',
            "would be 37 cells a side, more than 32; use cells of at least 0.581 m",
        ),
        ('extends = "ch4-flock-30"\n[radio]\ncell_m = 5e-324\n', "cells a side, more than 32"),
        ('extends = "nope"\n', "unknown scenario 'nope'"),
    ],
)
def test_invalid_scenarios_are_refused(tmp_path, text, fragment):
    with pytest.raises(sc.ScenarioError) as exc:
        sc.load(_write(tmp_path, text))
    msg = str(exc.value)
    assert fragment in msg and "\n" not in msg


def test_unreadable_scenario_files_are_one_line_errors(tmp_path):
    (tmp_path / "latin.toml").write_bytes(b'extends = "ch4-flock-30"\n# caf\xe9\n')
    (tmp_path / "dir.toml").mkdir()
    for name, fragment in (("latin.toml", "not UTF-8 text (byte 30)"), ("dir.toml", "cannot read it")):
        with pytest.raises(sc.ScenarioError, match=re.escape(fragment)) as exc:
            sc.load(str(tmp_path / name))
        assert "\n" not in str(exc.value)


def test_cli_refuses_bad_input_with_one_line_and_exit_2(tmp_path):
    bad = _write(tmp_path, 'extends = "ch4-flock-30"\n[run]\nrobotz = 3\n')
    (tmp_path / "a-file").write_text("")
    nowhere = ["--summary-json", str(tmp_path / "a-file" / "s.json"), "--transport", "inproc"]  # refused before the run
    for args in ([bad, "--transport", "inproc"], ["no-such-scenario"], ["--robots", "x"], ["--loss", "-1"], nowhere):
        r = subprocess.run([sys.executable, str(ROOT / "launch.py"), *args], capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error:")


def test_fleet_scenarios_lists_every_builtin():
    r = subprocess.run([sys.executable, "-m", "fleet.cli", "scenarios"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0
    lines = r.stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == sc.builtin_names()


def test_replace_validates_like_a_file():
    s = sc.load("ch4-flock-30")
    assert s.replace(run={"robots": 5}).run.robots == 5
    with pytest.raises(sc.ScenarioError):
        s.replace(radio={"loss": -0.1})


def test_start_poses_meet_the_separation_and_are_kept_per_scenario_and_seed():
    """Every robot starts ``init_min_separation_m`` from the others and clear of the target;
    the placement is computed once per (scenario, seed) and handed out as a fresh list."""
    import math

    from fleet.nodes import robot

    s = sc.load("ch4-flock-30")
    a = robot.initial_poses(s, 3)
    assert len(a) == s.run.robots and a == robot._place(s, 3)  # the kept list is the placement
    tx, ty = s.target.start_xy_m
    for i, (x, y, _) in enumerate(a):
        assert math.hypot(x - tx, y - ty) >= s.arena.init_min_target_distance_m
        assert all(math.hypot(x - u, y - v) >= s.arena.init_min_separation_m for u, v, _ in a[:i])
    a.clear()  # a caller's list is its own
    assert robot.initial_poses(s, 3) == robot._place(s, 3) != robot.initial_poses(s, 4)
    bigger = s.replace(run={"robots": 40})
    assert len(robot.initial_poses(bigger, 3)) == 40  # another scenario, another placement


def test_output_paths_and_ports_are_checked_when_the_command_line_is_read(tmp_path, capsys):
    from fleet.cli import main

    (tmp_path / "a-file").write_text("")
    blocked = str(tmp_path / "a-file" / "x")
    for argv, words in (
        (["metrics", "no-such-run", "--summary-json", blocked], "a-file is a file, not a directory"),
        (["plot", "no-such-run", "--out", blocked], "a-file is a file, not a directory"),
        (["review", "no-such-run", "--web", "--port", "99999"], "a port is 1..65535"),
        (["bench", "fanout", "--json", blocked], "a-file is a file, not a directory"),
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert words in err and err.startswith("error: ") and err.count("\n") == 1, err
