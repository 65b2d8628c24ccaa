"""Reproduce the Chapter 4 claims (and the rows the thesis lacks) over several seeds.

    python benchmarks/claims.py [--seeds 0-4] [--rows flock,naive,...] [--json FILE]

Every row is a built-in scenario plus overrides, run in-process (lockstep; the Zenoh
runtime gives the same trajectories). Prints one markdown table: per row, the sum of
contact events and the worst value of every other metric over the seeds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet import inproc, scenario  # noqa: E402

THESIS_L1 = {"l1_v": {"m": 2.0, "c": 30.0, "gamma": 1000.0}, "l1_w": {"m": 2.0, "c": 25.0, "gamma": 1000.0}}
PI_NOMINAL = {"kind": "pi", "pi_v": {"wn_rps": 7.8, "zeta": 0.8}, "pi_w": {"wn_rps": 7.8, "zeta": 0.8}}
PI_HIGH = {"kind": "pi", "pi_v": {"wn_rps": 20.0, "zeta": 0.8}, "pi_w": {"wn_rps": 20.0, "zeta": 0.8}}

ROWS: dict[str, tuple[str, str, dict]] = {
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


def seeds_arg(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=seeds_arg, default=seeds_arg("0-4"))
    ap.add_argument("--rows", default=",".join(ROWS))
    ap.add_argument("--json", type=Path)
    ap.add_argument("--from-json", type=Path, action="append", default=[], help="render saved results instead of running")
    args = ap.parse_args()
    results: dict[str, list[dict]] = {}
    for path in args.from_json:
        results.update(json.loads(path.read_text()))
    if not args.from_json:
        names = args.rows.split(",")
        jobs = [(ROWS[n][1], ROWS[n][2], seed) for n in names for seed in args.seeds]
        out = iter(inproc.sweep(jobs))  # all cores, identical to sequential runs
        for name in names:
            s = scenario.load(ROWS[name][1])
            results[name] = []
            for _ in args.seeds:
                r = next(out)
                r.pop("final_truth"), r.pop("final_target")
                r.update(d_e_m=s.design.d_e_m, r_c_m=s.flocking.r_c_m, target_speed_mps=s.target.speed_mps)
                results[name].append(r)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    print(table(results))
    print(f"\nworst case over seeds {args.seeds[0]}-{args.seeds[-1]}; command: python benchmarks/claims.py --seeds {args.seeds[0]}-{args.seeds[-1]}")


def table(results: dict[str, list[dict]]) -> str:
    rows = [
        "| row | contacts r-r / r-t | min robot dist (m) | min sim dist (m) | max / RMS tracking err (m) | d_e (m) | final components | speed mismatch (% v_t) | heading mismatch (rad) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, rs in results.items():
        label = ROWS[name][0]
        cr = sum(r["collisions_robot_robot"] for r in rs)
        ct = sum(r["collisions_robot_target"] for r in rs)
        mr = min(r["min_robot_distance_m"] for r in rs)
        ms = min(r["min_simulator_distance_m"] for r in rs)
        te = max(r["max_tracking_error_m"] for r in rs)
        rms = max(r["rms_tracking_error_m"] for r in rs)
        fc = max(r["final_components"] for r in rs)
        sp = max(r["final_speed_mismatch_mps"] / r["target_speed_mps"] for r in rs) * 100
        hd = max(r["final_heading_mismatch_rad"] for r in rs)
        rows.append(f"| {label} | {cr} / {ct} | {mr:.2f} | {ms:.2f} (r_c {rs[0]['r_c_m']:g}) | {te:.3g} / {rms:.3g} | {rs[0]['d_e_m']:g} | {fc} | {sp:.2g} | {hd:.2g} |")
    return "\n".join(rows)


if __name__ == "__main__":
    main()
