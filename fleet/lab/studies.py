"""The studies the README reports on the inner loop (Chapter 5 and beyond the thesis), each
one command (``fleet study NAME``) over lockstep, seeded runs, so their tables are exact.

* :func:`sampled` (Study A, how slow may the robot's computer be): the control period T_s
  against the continuous L1 law sampled naively, the piecewise-constant law and a PI at the
  same T_s, on one velocity channel and on a fleet; the largest T_s at which each keeps the
  d_e tube.
* :func:`robustness` (Study B, where L1 earns its keep): the L1 design against the PI placed
  on the nominal plant and a high-gain PI, under stresses of what each design assumes:
  camera noise and latency, an unmodelled actuator lag, a gain that halves mid-run, fast
  disturbances, and saturation.
* :func:`naive_regime` (Fig 4.5(b)): contacts of the naive (proportional) design against its
  gain, the body radius and the start density.
* :func:`chapter3` (Section 3.5): the double-integrator agents' three claims over seeds,
  the estimator under radio loss and latency, and the L1 agents against a PD loop.
* :func:`chapter2` (Section 2.6): the UAVs' orbits with each guidance law, the estimator
  against Theorem 1, the static law failing on the moving target, and the cooperative
  phases under radio loss and latency.
* :func:`rejoin` (faults on a schedule): how long the flock takes to re-form after a
  partition of two halves and after a robot restarts.
* :func:`envelope` (the impairment envelope): loss (Bernoulli and in bursts) against latency,
  and which of the fleet's guarantees hold in each cell over every seed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fleet import scenario as sc
from fleet.control import inner
from fleet.lab import sweep as sw
from fleet.nodes.robot import robot_plant

PERIODS_S = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)
SAMPLED_DESIGNS = {  # label -> [inner] overrides (period_s added per row)
    "L1, continuous law sampled naively": {"kind": "l1"},
    "L1, piecewise-constant law": {"kind": "l1-piecewise"},
    "PI on the nominal plant (7.8 rad/s)": {
        "kind": "pi",
        "pi_v": {"wn_rps": 7.8, "zeta": 0.8},
        "pi_w": {"wn_rps": 7.8, "zeta": 0.8},
    },
}
PI_NOMINAL = SAMPLED_DESIGNS["PI on the nominal plant (7.8 rad/s)"]
PI_HIGH = {"kind": "pi", "pi_v": {"wn_rps": 20.0, "zeta": 0.8}, "pi_w": {"wn_rps": 20.0, "zeta": 0.8}}
ROBUST_DESIGNS = {"L1": {"inner": {"kind": "l1"}}, "PI nominal": {"inner": PI_NOMINAL}, "PI high-gain": {"inner": PI_HIGH}}


def _stresses() -> list[tuple[str, dict[str, Any]]]:
    """Study B's rows: a label and the scenario overrides that stress the fleet."""
    out: list[tuple[str, dict[str, Any]]] = [("none", {})]
    for noise_cm in (0.5, 2.0, 5.0):
        for lat_ms in (0, 100, 300):
            out.append(
                (
                    f"camera noise {noise_cm:g} cm, latency {lat_ms} ms",
                    {
                        "positioning": {
                            "mode": "global",
                            "pos_noise_m": noise_cm / 100,
                            "heading_noise_rad": noise_cm / 100,
                            "latency_s": lat_ms / 1000,
                        }
                    },
                )
            )
    for lag in (0.1, 0.2, 0.3):
        out.append((f"actuator lag {lag:g} s", {"plant": {"v": {"lag_s": lag}, "w": {"lag_s": lag}}}))
    out.append(
        (
            "gain halves at t = 30 s",
            {"plant": {"v": {"gain_change_at_s": 30.0, "gain_factor": 0.5}, "w": {"gain_change_at_s": 30.0, "gain_factor": 0.5}}},
        )
    )
    out.append(
        ("disturbances 10x faster", {"plant": {"v": {"disturbance": {"freq_rps": 1.0}}, "w": {"disturbance": {"freq_rps": 1.0}}}})
    )
    for limit in (1.8, 1.6):
        out.append((f"speed limit {limit:g} m/s (demand up to 1.5)", {"plant": {"v": {"limit": limit}}}))
    return out


STRESSES = _stresses()


# ----------------------------------------------------------------------------- one channel


@dataclass(frozen=True)
class ChannelRun:
    """One velocity channel of robot 0 of a scenario, commanded v_c(t) = 1 + 0.3 sin(0.5 t)
    (what a simulator asks for in the flock) for ``duration_s``: the worst and RMS |v - v_c|
    after ``settle_s``."""

    max_error: float
    rms_error: float


COMMAND = (1.0, 0.3, 0.5)  # v_c(t) = a + b sin(w t): the flock's typical demand, m/s and rad/s
SETTLE_S = 2.0  # the start transient is left out


def channel_run(s: sc.Scenario, seed: int = 0, duration_s: float = 30.0) -> ChannelRun:
    """Drive the speed channel of robot 0 of ``s`` with its inner loop (pure: no node, no bus)."""
    plant = robot_plant(s, 0, seed)
    ch = plant.v
    cv, _ = inner.build(s, (s.plant.v, s.plant.w), s.h)
    st = cv.init() if cv is not None else None
    v = 0.0
    errs = []
    a, b, w = COMMAND
    for k in range(int(round(duration_s / s.h))):
        t = k * s.h
        v_c = a + b * math.sin(w * t)
        if cv is None:
            u = v_c
            v = v_c
        else:
            u, st = cv.step(st, v, v_c)
            v, _ = ch.step(v, u, t)
        if t >= SETTLE_S:
            errs.append(v - (a + b * math.sin(w * (t + s.h))))
    e = np.abs(np.asarray(errs))
    return ChannelRun(float(e.max()) if e.size else math.nan, float(np.sqrt(np.mean(e**2))) if e.size else math.nan)


# ----------------------------------------------------------------------------- studies


def _contacts(summary: dict[str, Any]) -> int:
    """Robot-robot and robot-target contacts of one run."""
    return summary["collisions_robot_robot"] + summary["collisions_robot_target"]


def _fleet_over(robots: int | None, duration_s: float | None) -> dict[str, Any]:
    run: dict[str, Any] = {}
    if robots:
        run["robots"] = robots
    if duration_s:
        run["duration_s"] = duration_s
    return {"run": run} if run else {}


def sampled(
    out: Path,
    seeds: Sequence[int] = (0,),
    jobs: int = 1,
    robots: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    ref: str = "ch4-flock-30",
) -> dict[str, Any]:
    """Study A. Returns ``{"channel": rows, "fleet": rows, "largest_in_tube": {design: T_s}}``."""
    base = sc.load(ref)
    d_e = base.design.d_e_m
    channel, jobs_list, cells = [], [], []
    for label, design in SAMPLED_DESIGNS.items():
        for T in PERIODS_S:
            over = sc.merge(_fleet_over(robots, duration_s), {"inner": {**design, "period_s": T}})
            s = base.replace(**over)
            r = channel_run(s)
            channel.append({"design": label, "T_s": T, "max |v - v_c| (m/s)": r.max_error, "RMS (m/s)": r.rms_error})
            cells.append((label, T))
            jobs_list += [(json.dumps([label, T, seed]), over, seed) for seed in seeds]
    got = sw.run_all(ref, jobs_list, out, jobs, progress)
    fleet = []
    for label, T in cells:
        runs = [got[json.dumps([label, T, seed])] for seed in seeds]
        worst = max(r["max_tracking_error_m"] for r in runs)
        fleet.append(
            {
                "design": label,
                "T_s": T,
                "seeds": len(runs),
                "max tracking error (m)": worst,
                "RMS tracking error (m)": max(r["rms_tracking_error_m"] for r in runs),
                "contacts": sum(_contacts(r) for r in runs),
                "final components": max(r["final_components"] for r in runs),
                "in the d_e tube": worst < d_e,
            }
        )
    largest = {}
    for label in SAMPLED_DESIGNS:
        ok = [row["T_s"] for row in fleet if row["design"] == label and row["in the d_e tube"]]
        largest[label] = max(ok) if ok else None
    report = {"scenario": ref, "d_e_m": d_e, "seeds": list(seeds), "channel": channel, "fleet": fleet, "largest_in_tube": largest}
    (out / "study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    return report


def robustness(
    out: Path,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    jobs: int = 1,
    robots: int | None = 10,
    duration_s: float | None = 60.0,
    progress: Callable[[int, int, float], None] | None = None,
    ref: str = "ch4-hetero-30",
) -> dict[str, Any]:
    """Study B. Returns ``{"rows": [...]}``: per stress and design, worst over the seeds."""
    base_over = _fleet_over(robots, duration_s)
    jobs_list, cells = [], []
    for stress, s_over in STRESSES:
        for design, d_over in ROBUST_DESIGNS.items():
            over = sc.merge(sc.merge(base_over, s_over), d_over)
            cells.append((stress, design))
            jobs_list += [(json.dumps([stress, design, seed]), over, seed) for seed in seeds]
    for _, over, _ in jobs_list[:: len(seeds)]:
        sc.load(ref).replace(**over)  # every cell loads before any run (a one-line error otherwise)
    got = sw.run_all(ref, jobs_list, out, jobs, progress)
    rows = []
    for stress, design in cells:
        runs = [got[json.dumps([stress, design, seed])] for seed in seeds]
        rows.append(
            {
                "stress": stress,
                "design": design,
                "seeds": len(runs),
                "max tracking error (m)": max(r["max_tracking_error_m"] for r in runs),
                "RMS tracking error (m)": float(np.mean([r["rms_tracking_error_m"] for r in runs])),
                "contacts": sum(_contacts(r) for r in runs),
                "min robot distance (m)": min(r["min_robot_distance_m"] for r in runs),
                "final components": max(r["final_components"] for r in runs),
                "speed mismatch (m/s)": max(r["final_speed_mismatch_mps"] for r in runs),
            }
        )
    report = {"scenario": ref, "robots": robots, "duration_s": duration_s, "seeds": list(seeds), "rows": rows}
    (out / "study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    return report


NAIVE_GAINS = (2.0, 4.0, 8.0, 16.0)
NAIVE_BODIES_M = (0.25, 0.4, 0.5)
NAIVE_BOXES_M = (20.0, 12.0)  # start box half-width: the scenario's, and a denser start


def naive_regime(
    out: Path,
    seeds: Sequence[int] = (0, 1, 2),
    jobs: int = 1,
    robots: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    ref: str = "ch4-naive-30",
) -> dict[str, Any]:
    """Fig 4.5(b): contacts of the naive design against gain x body radius x start box.

    The design check r_c - 2 d_e >= 2 body radius is kept by declaring d_e = (r_c - 2
    body) / 2 for the larger bodies (the naive design leaves any such tube anyway)."""
    base = sc.load(ref)
    jobs_list, cells = [], []
    for k in NAIVE_GAINS:
        for body in NAIVE_BODIES_M:
            for box in NAIVE_BOXES_M:
                d_e = min(base.design.d_e_m, (base.flocking.r_c_m - 2 * body) / 2)
                over = sc.merge(
                    _fleet_over(robots, duration_s),
                    {
                        "inner": {"proportional": {"k_v": k, "k_w": k}},
                        "arena": {"body_radius_m": body, "init_x_m": [-box, box], "init_y_m": [-box, box]},
                        "design": {"d_e_m": d_e},
                    },
                )
                cells.append((k, body, box))
                jobs_list += [(json.dumps([k, body, box, seed]), over, seed) for seed in seeds]
    got = sw.run_all(ref, jobs_list, out, jobs, progress)
    rows = []
    for k, body, box in cells:
        runs = [got[json.dumps([k, body, box, seed])] for seed in seeds]
        rows.append(
            {
                "gain k_u (1/s)": k,
                "body radius (m)": body,
                "start box (m)": f"±{box:g}",
                "seeds": len(runs),
                "contacts": sum(_contacts(r) for r in runs),
                "runs with contact": sum(1 for r in runs if _contacts(r)),
                "max tracking error (m)": max(r["max_tracking_error_m"] for r in runs),
                "min robot distance (m)": min(r["min_robot_distance_m"] for r in runs),
            }
        )
    report = {"scenario": ref, "seeds": list(seeds), "rows": rows}
    (out / "study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    return report


CH3_ROWS: tuple[tuple[str, str, dict[str, Any]], ...] = (  # label, scenario, overrides
    ("ideal law on the uncertain agents (Figs 3.4-3.5)", "ch3-naive-4", {}),
    ("L1 cascade (Fig 3.6)", "ch3-flock-4", {}),
    ("PD loop on the virtual agent (not in the thesis)", "ch3-flock-4", {"agents": {"control": "pd"}}),
    ("L1 cascade, 4 of 10 blind (Figs 3.7-3.8)", "ch3-flock-10", {}),
    ("the same, 30 % loss and 100 ms latency (not in the thesis)", "ch3-flock-10", {"radio": {"loss": 0.3, "latency_ms": 100.0}}),
    ("the same with a PD loop (not in the thesis)", "ch3-flock-10", {"agents": {"control": "pd"}}),
)


def chapter3(
    out: Path,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    jobs: int = 1,
    robots: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Section 3.5 over seeds: one row per (scenario, change), worst case over the seeds
    (mean for the velocity mismatch and the link breaks). ``robots`` is ignored (each
    scenario has the thesis's count)."""
    got: dict[str, dict[str, Any]] = {}
    for ref in dict.fromkeys(r[1] for r in CH3_ROWS):
        todo = [
            (json.dumps([label, seed]), sc.merge(_fleet_over(None, duration_s), over), seed)
            for label, r, over in CH3_ROWS
            if r == ref
            for seed in seeds
        ]
        got.update(sw.run_all(ref, todo, out, jobs, progress))
    rows = []
    for label, ref, over in CH3_ROWS:
        runs = [got[json.dumps([label, seed])] for seed in seeds]
        row: dict[str, Any] = {
            "scenario": ref,
            "change": label,
            "seeds": len(runs),
            "contacts": sum(r["collisions_robot_robot"] for r in runs),
            "min agent distance (m)": min(r["min_robot_distance_m"] for r in runs),
            "max ||q - q_id|| (m)": max(r["max_tracking_error_m"] for r in runs),
            "final velocity mismatch (m/s, mean)": float(np.mean([r["final_velocity_mismatch_mps"] for r in runs])),
            "final components (max)": max(r["final_components"] for r in runs),
            "link breaks (mean)": float(np.mean([r["link_breaks"] for r in runs])),
        }
        told = not sc.load(ref).replace(**over).agents.estimate  # told the target: nothing estimated
        for col, key in (
            ("estimate converged (s, max)", "target_estimate_converged_s"),
            ("final estimate error, blind (m, max)", "target_estimate_final_error_blind_m"),
            ("final disagreement (m, max)", "consensus_disagreement_final_m"),
        ):
            row[col] = "told" if told else max(r.get(key, math.nan) for r in runs)
        rows.append(row)
    report = {"seeds": list(seeds), "rows": rows}
    (out / "study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    return report


CV, TV, COOP = "ch2-constant-velocity", "ch2-time-varying", "ch2-cooperative-3"
CH2_ROWS: tuple[tuple[str, str, dict[str, Any]], ...] = (  # label, scenario, overrides
    ("static target, (2.16), camera and estimator (Fig 2.3)", "ch2-static", {}),
    ("10 m/s target, (2.25), camera and estimator (Fig 2.4)", CV, {}),
    ("10 m/s target, (2.25), true target velocity", CV, {"uavs": {"feedback": "truth"}}),
    ("10 m/s target, (2.16) as in [61] (Fig 2.5)", "ch2-constant-velocity-2-16", {}),
    ("10 m/s target, (2.25), Gamma_c = 2000 and 1 px noise (not in the thesis)", CV, {"uavs": {"estimator": {"gain": 2000.0}}}),
    (
        "10 m/s target, (2.25), Gamma_c = 2000, noise-free camera (Theorem 1's conditions)",
        CV,
        {"uavs": {"estimator": {"gain": 2000.0}, "camera": {"noise_std_px": 0.0}}},
    ),
    ("10 m/s target, (2.25), 0.5 s camera latency (not in the thesis)", CV, {"uavs": {"camera_latency_s": 0.5}}),
    ("weaving target, (2.29), true target motion (Fig 2.6)", TV, {}),
    ("weaving target, (2.29) fed by the estimator (not in the thesis)", TV, {"uavs": {"feedback": "estimate"}}),
    (
        "weaving target, (2.25) fed by the estimator (the flight test's law)",
        TV,
        {"uavs": {"law": "constant-velocity", "feedback": "estimate"}},
    ),
    ("3 UAVs, (2.32), string topology (Fig 2.8)", COOP, {}),
    ("3 UAVs, 30 % loss, 200 ms latency (not in the thesis)", COOP, {"radio": {"loss": 0.3, "latency_ms": 200.0}}),
    ("3 UAVs, 50 % loss, 1 s latency", COOP, {"radio": {"loss": 0.5, "latency_ms": 1000.0}}),
    ("3 UAVs, 80 % loss, 2 s latency", COOP, {"radio": {"loss": 0.8, "latency_ms": 2000.0}}),
    (
        "3 UAVs, 30 % loss, 200 ms latency, phases not carried forward",
        COOP,
        {"radio": {"loss": 0.3, "latency_ms": 200.0}, "uavs": {"extrapolate_phases": False}},
    ),
    (
        "3 UAVs, 50 % loss, 1 s latency, phases not carried forward",
        COOP,
        {"radio": {"loss": 0.5, "latency_ms": 1000.0}, "uavs": {"extrapolate_phases": False}},
    ),
)


def chapter2(
    out: Path,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    jobs: int = 1,
    robots: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Section 2.6 over seeds: one row per (scenario, change), the worst case over the seeds
    of every column (the metrics of :mod:`fleet.analysis.uavs`; "final": over the last two
    orbit periods). ``robots`` is ignored (each scenario has the thesis's count)."""
    got: dict[str, dict[str, Any]] = {}
    for ref in dict.fromkeys(r[1] for r in CH2_ROWS):
        todo = [
            (json.dumps([label, seed]), sc.merge(_fleet_over(None, duration_s), over), seed)
            for label, r, over in CH2_ROWS
            if r == ref
            for seed in seeds
        ]
        for _, over, _ in todo[:: len(seeds)]:
            sc.load(ref).replace(**over)  # every row loads before any run (a one-line error otherwise)
        got.update(sw.run_all(ref, todo, out, jobs, progress))
    worst = lambda runs, key: max((r.get(key, math.nan) for r in runs), key=lambda v: -math.inf if v != v else v)  # noqa: E731
    rows = []
    for label, ref, _ in CH2_ROWS:
        runs = [got[json.dumps([label, seed])] for seed in seeds]
        coop = "uav_phase_error_final_deg" in runs[0]
        cam = "uav_estimator_frames" in runs[0]  # the camera was on
        est = lambda key, runs=runs, cam=cam: worst(runs, key) if cam else "-"  # noqa: E731
        row: dict[str, Any] = {
            "scenario": ref,
            "change": label,
            "seeds": len(runs),
            "final range error, mean (m)": worst(runs, "uav_range_error_final_m"),
            "final range error, max (m)": worst(runs, "uav_range_error_final_max_m"),
            "range settled within 2 % (s)": worst(runs, "uav_range_settled_s"),
            "final eta_r, max (deg)": worst(runs, "uav_eta_r_final_max_deg"),
            "final estimate error (m/s)": est("uav_velocity_error_final_mps"),
            "estimate error after the transient, max (m/s)": est("uav_velocity_error_after_transient_max_mps"),
            "Theorem 1 precision (m/s)": est("uav_theorem1_precision_mps"),
            "frames outside Theorem 1": sum(r["uav_theorem1_violations"] for r in runs) if cam else "-",
            "final phase error (deg)": worst(runs, "uav_phase_error_final_deg") if coop else "-",
            "phases settled within 2 deg (s)": worst(runs, "uav_phase_settled_s") if coop else "-",
        }
        rows.append(row)
    report = {"seeds": list(seeds), "rows": rows}
    (out / "study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    return report


def _rejoin_faults(robots: int) -> dict[str, list[str]]:
    half = robots // 2
    return {
        "partition of two halves, 10 s": [f"partition:0-{half - 1}|{half}-{robots - 1}@25s-35s"],
        "robot 5 killed, restarted 10 s later": ["kill:robot-5@25s", "restart:robot-5@35s"],
    }


def rejoin(
    out: Path,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    jobs: int = 1,
    robots: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    ref: str = "ch4-flock-30",
) -> dict[str, Any]:
    """Partitions and rejoins: how long the flock takes to be one component again (for good)
    after a 10 s partition of two halves, and after a robot killed for 10 s restarts
    (``flock_reformed_s`` of :func:`fleet.analysis.metrics.compute`), from 25-35 s of the run."""
    from fleet.scenario import faults

    n = robots or sc.load(ref).run.robots
    base_over = _fleet_over(robots, duration_s)
    jobs_list = []
    cases = _rejoin_faults(n)
    for label, specs in cases.items():
        over = sc.merge(base_over, {"faults": [sc.to_dict(faults.parse(x)) for x in specs]})
        sc.load(ref).replace(**over)  # a one-line error before any run
        jobs_list += [(json.dumps([label, seed]), over, seed) for seed in seeds]
    got = sw.run_all(ref, jobs_list, out, jobs, progress)
    rows = []
    for label, specs in cases.items():
        runs = [got[json.dumps([label, seed])] for seed in seeds]
        t = [r["flock_reformed_s"] for r in runs]
        ok = [x for x in t if x is not None and math.isfinite(x)]
        rows.append(
            {
                "fault": label,
                "faults": " ".join(f"`{x}`" for x in specs).replace("|", "\\|"),  # a Markdown table cell
                "seeds": len(runs),
                "re-formed after, median (s)": float(np.median(ok)) if ok else math.nan,
                "max (s)": max(ok) if ok else math.nan,
                "never": len(t) - len(ok),
                "contacts": sum(_contacts(r) for r in runs),
                "min robot distance (m)": min(r["min_robot_distance_m"] for r in runs),
                "final components": max(r["final_components"] for r in runs),
            }
        )
    report = {"scenario": ref, "seeds": list(seeds), "rows": rows, "per_seed": {k: v for k, v in got.items()}}
    (out / "study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    return report


ENVELOPE_LOSS = (0, 0.1, 0.3, 0.5, 0.7)
ENVELOPE_LATENCY_MS = (0, 50, 200, 500)
ENVELOPE_BURSTS = {"radio.loss": (0.3, 0.7), "radio.latency_ms": (0, 200), "radio.burst_len": (3,)}  # mean burst length 3


def guarantees(s: sc.Scenario, runs: Sequence[dict[str, Any]]) -> list[str]:
    """The fleet's guarantees that hold in every one of ``runs``: ``contact`` (no robot-robot
    or robot-target contact), ``r_c`` (simulators never closer than the barrier of (4.5)),
    ``d_e`` (every robot within d_e of its simulator), ``flock`` (one radio-range component
    at the end)."""
    held = []
    if all(_contacts(r) == 0 for r in runs):
        held.append("contact")
    if all(r["min_simulator_distance_m"] >= s.flocking.r_c_m for r in runs):
        held.append("r_c")
    if all(r["max_tracking_error_m"] <= s.design.d_e_m for r in runs):
        held.append("d_e")
    if all(r["final_components"] == 1 for r in runs):
        held.append("flock")
    return held


def envelope(
    out: Path,
    seeds: Sequence[int] = (0, 1, 2),
    jobs: int = 1,
    robots: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    ref: str = "ch4-flock-30",
) -> dict[str, Any]:
    """The impairment envelope: a sweep of loss x latency (Bernoulli, in ``out/bernoulli``) and
    of two losses x two latencies in bursts (``out/bursts``), the same runs as ``fleet sweep``
    with those ``--set`` values (resumable). One row per cell: the worst over the seeds and the
    :func:`guarantees` held in every seed."""
    s = sc.load(ref)
    base = _fleet_over(robots, duration_s)
    fixed = [sw.Param(tuple(k.split(".")), (v,)) for k, v in _flat(base)]
    grids = {
        "bernoulli": {"radio.loss": ENVELOPE_LOSS, "radio.latency_ms": ENVELOPE_LATENCY_MS},
        "bursts": ENVELOPE_BURSTS,
    }
    rows = []
    for name, grid in grids.items():
        params = fixed + [sw.Param(tuple(k.split(".")), tuple(v)) for k, v in grid.items()]
        got = sw.sweep(ref, params, list(seeds), out / name, jobs=jobs, progress=progress)
        cells: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
        for r in got:
            p = r["params"]
            cells.setdefault((p["radio.loss"], p.get("radio.burst_len", 1), p["radio.latency_ms"]), []).append(r["summary"])
        for (loss, burst, lat), runs in cells.items():
            n = (robots or s.run.robots) * (duration_s or s.run.duration_s)
            rows.append(
                {
                    "loss": f"{100 * loss:.0f} %",
                    "bursts": "Bernoulli" if burst == 1 else f"L = {burst:g}",
                    "latency (ms)": lat,
                    "seeds": len(runs),
                    "contacts": sum(_contacts(r) for r in runs),
                    "min simulator distance (m)": min(r["min_simulator_distance_m"] for r in runs),
                    "min robot distance (m)": min(r["min_robot_distance_m"] for r in runs),
                    "max tracking error (m)": max(r["max_tracking_error_m"] for r in runs),
                    "final components": max(r["final_components"] for r in runs),
                    "speed mismatch (m/s)": max(r["final_speed_mismatch_mps"] for r in runs),
                    "neighbours forgotten per robot and s": max(r["radio_forgotten"] for r in runs) / n,
                    "guarantees held": ", ".join(guarantees(s, runs)) or "none",
                }
            )
    report = {"scenario": ref, "seeds": list(seeds), "rows": rows}
    (out / "study.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    return report


def _flat(over: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``{"run": {"robots": 10}}`` -> ``[("run.robots", 10)]``."""
    out: list[tuple[str, Any]] = []
    for k, v in over.items():
        if isinstance(v, dict):
            out += _flat(v, f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", v))
    return out
