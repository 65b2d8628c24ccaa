"""``fleet bench claims``: the Chapter 4 claims (and the rows the thesis lacks) over several seeds.

Every row is a built-in scenario plus overrides, run in-process (lockstep; the Zenoh runtime
gives the same trajectories), all jobs on all cores (:func:`fleet.runtime.inproc.sweep`).
The table gives, per row, the sum of contact events and the worst value of every other
metric over the seeds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fleet import scenario
from fleet.runtime import inproc
from fleet.runtime.multihost import id_ranges

THESIS_L1 = {"l1_v": {"m": 2.0, "c": 30.0, "gamma": 1000.0}, "l1_w": {"m": 2.0, "c": 25.0, "gamma": 1000.0}}
PI_NOMINAL = {"kind": "pi", "pi_v": {"wn_rps": 7.8, "zeta": 0.8}, "pi_w": {"wn_rps": 7.8, "zeta": 0.8}}
PI_HIGH = {"kind": "pi", "pi_v": {"wn_rps": 20.0, "zeta": 0.8}, "pi_w": {"wn_rps": 20.0, "zeta": 0.8}}

ROWS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "ideal": ("(a) ideal-integrator design on ideal integrators", "ch4-ideal-30", {}),
    "naive": ("(b) ideal-integrator design on slow dynamics", "ch4-naive-30", {}),
    "flock": ("(c) L1 cascade on slow dynamics + disturbances", "ch4-flock-30", {}),
    "turn": ("(d) L1 cascade, 20 robots, target turns at 15 s", "ch4-turn-20", {}),
    "thesis-l1": ("L1 with the thesis's printed m, c, Gamma", "ch4-flock-30", {"inner": THESIS_L1}),
    "nocascade": ("no cascade: robots exchange measured states, L1 inner", "ch4-flock-30", {"flocking": {"cascade": False}}),
    "hetero-l1": ("heterogeneous fleet, L1", "ch4-hetero-30", {}),
    "hetero-pi": ("heterogeneous fleet, PI placed on the nominal plant (7.8 rad/s)", "ch4-hetero-30", {"inner": PI_NOMINAL}),
    "hetero-pi-high": ("heterogeneous fleet, high-gain PI (20 rad/s)", "ch4-hetero-30", {"inner": PI_HIGH}),
    "testbed": ("testbed (Section 4.5), 5 robots, four cameras", "testbed", {}),
}


def run(names: list[str], seeds: list[int], duration_s: float | None = None) -> dict[str, list[dict[str, Any]]]:
    """Every row at every seed: per row, the metrics of each seed (plus d_e, r_c, target
    speed); ``duration_s``: shorter runs than the scenarios' (``fleet bench --quick``)."""
    short = {} if duration_s is None else {"run": {"duration_s": duration_s}}
    jobs = [(ROWS[n][1], {**ROWS[n][2], **short}, seed) for n in names for seed in seeds]
    out = iter(inproc.sweep(jobs))  # all cores, identical to sequential runs
    results: dict[str, list[dict[str, Any]]] = {}
    for name in names:
        s = scenario.load(ROWS[name][1])
        results[name] = []
        for _ in seeds:
            r = next(out)
            r.pop("final_truth"), r.pop("final_target")
            r.update(d_e_m=s.design.d_e_m, r_c_m=s.flocking.r_c_m, target_speed_mps=s.target.speed_mps)
            results[name].append(r)
    return results


def load(paths: list[Path]) -> tuple[dict[str, list[dict[str, Any]]], list[int] | None]:
    """Saved results: reports of this benchmark (their ``results``, and their seeds) or bare
    ``{row: [metrics, ...]}`` files (seeds unknown: None)."""
    results: dict[str, list[dict[str, Any]]] = {}
    seeds: list[int] | None = None
    for path in paths:
        data = json.loads(path.read_text())
        if data.get("benchmark") == "claims":
            results.update(data["results"])
            seeds = data["params"]["seeds"]
        else:
            results.update(data)
    return results, seeds


def main(
    names: list[str], seeds: list[int], from_json: list[Path] | None = None, duration_s: float | None = None
) -> dict[str, Any]:
    """Run the rows at the seeds (or read saved results from ``from_json`` instead); the report."""
    if from_json:
        results, saved = load(from_json)
        seeds = saved if saved is not None else seeds
    else:
        results = run(names, seeds, duration_s)
    return {
        "benchmark": "claims",
        "command": f"fleet bench claims --seeds {id_ranges(seeds)}"
        + ("" if list(results) == list(ROWS) else f" --rows {','.join(results)}"),
        "params": {"rows": list(results), "seeds": seeds, "duration_s": duration_s},
        "results": results,
        "rows": [worst(name, rs) for name, rs in results.items()],
    }


def worst(name: str, rs: list[dict[str, Any]]) -> dict[str, Any]:
    """One table row: the sum of contacts and the worst of every other metric over the seeds."""
    return {
        "row": name,
        "label": ROWS[name][0] if name in ROWS else name,
        "seeds": len(rs),
        "collisions_robot_robot": sum(r["collisions_robot_robot"] for r in rs),
        "collisions_robot_target": sum(r["collisions_robot_target"] for r in rs),
        "min_robot_distance_m": min(r["min_robot_distance_m"] for r in rs),
        "min_simulator_distance_m": min(r["min_simulator_distance_m"] for r in rs),
        "r_c_m": rs[0]["r_c_m"],
        "max_tracking_error_m": max(r["max_tracking_error_m"] for r in rs),
        "rms_tracking_error_m": max(r["rms_tracking_error_m"] for r in rs),
        "d_e_m": rs[0]["d_e_m"],
        "final_components": max(r["final_components"] for r in rs),
        "speed_mismatch_pct": max(r["final_speed_mismatch_mps"] / r["target_speed_mps"] for r in rs) * 100,
        "heading_mismatch_rad": max(r["final_heading_mismatch_rad"] for r in rs),
    }


def render(report: dict[str, Any]) -> str:
    out = [
        "| row | contacts r-r / r-t | min robot dist (m) | min sim dist (m) | max / RMS tracking err (m) | d_e (m) | final components | speed mismatch (% v_t) | heading mismatch (rad) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for w in report["rows"]:
        out.append(
            f"| {w['label']} | {w['collisions_robot_robot']} / {w['collisions_robot_target']} | {w['min_robot_distance_m']:.2f} "
            f"| {w['min_simulator_distance_m']:.2f} (r_c {w['r_c_m']:g}) | {w['max_tracking_error_m']:.3g} / {w['rms_tracking_error_m']:.3g} "
            f"| {w['d_e_m']:g} | {w['final_components']} | {w['speed_mismatch_pct']:.2g} | {w['heading_mismatch_rad']:.2g} |"
        )
    seeds = report["params"]["seeds"]
    out.append(f"\nworst case over seeds {id_ranges(seeds)}; command: {report['command']}")
    return "\n".join(out)
