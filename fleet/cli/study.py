"""``fleet study sampled|robustness|naive-regime|chapter2|chapter3|rejoin|envelope --out DIR``: the studies of the
README (:mod:`fleet.lab.studies`), resumable like a sweep, printed as Markdown tables."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from fleet.cli.args import id_list, number_arg
from fleet.cli.sweep import progress
from fleet.lab import studies
from fleet.lab.sweep import markdown

DEFAULT_SEEDS = {
    "sampled": [0],
    "robustness": [0, 1, 2, 3, 4],
    "naive-regime": [0, 1, 2],
    "chapter2": [0, 1, 2, 3, 4],
    "chapter3": [0, 1, 2, 3, 4],
    "rejoin": [0, 1, 2, 3, 4],
    "envelope": [0, 1, 2],
}


def cmd_study(args: argparse.Namespace) -> int:
    kw: dict[str, Any] = {"seeds": args.seeds or DEFAULT_SEEDS[args.study], "jobs": args.jobs, "progress": progress}
    if args.robots is not None:
        kw["robots"] = args.robots
    if args.duration_s is not None:
        kw["duration_s"] = args.duration_s
    if args.study == "sampled":
        rep = studies.sampled(args.out, **kw)
        text = "One velocity channel (robot 0 of ch4-flock-30, v_c = 1 + 0.3 sin 0.5t):\n\n" + markdown(rep["channel"])
        text += "\n\nThe fleet (worst over the seeds):\n\n" + markdown(rep["fleet"])
        text += "\n\nLargest T_s within the d_e tube: " + ", ".join(f"{k}: {v}" for k, v in rep["largest_in_tube"].items())
    elif args.study == "robustness":
        text = markdown(studies.robustness(args.out, **kw)["rows"])
    elif args.study == "chapter2":
        text = markdown(studies.chapter2(args.out, **kw)["rows"])
    elif args.study == "chapter3":
        text = markdown(studies.chapter3(args.out, **kw)["rows"])
    elif args.study == "rejoin":
        text = markdown(studies.rejoin(args.out, **kw)["rows"])
    elif args.study == "envelope":
        text = markdown(studies.envelope(args.out, **kw)["rows"])
    else:
        text = markdown(studies.naive_regime(args.out, **kw)["rows"])
    (args.out / "table.md").write_text(text + "\n")
    print(text)
    print(f"study in {args.out} (runs.jsonl, study.json, table.md)", file=sys.stderr)
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("study", help="the inner-loop studies of the README (tables from lockstep, seeded runs)")
    p.add_argument("study", choices=sorted(DEFAULT_SEEDS), help="which study")
    p.add_argument("--out", type=Path, required=True, help="study directory (resumed if it holds runs)")
    p.add_argument(
        "--seeds",
        type=id_list,
        help="seeds (default: sampled 0, robustness 0-4, naive-regime 0-2, chapter2 0-4, chapter3 0-4, rejoin 0-4, envelope 0-2)",
    )
    p.add_argument("--jobs", type=int, default=1, help="parallel runs (default 1)")
    p.add_argument("--robots", type=int, help="robots per fleet run (default: the study's)")
    p.add_argument("--duration-s", type=number_arg(0.0, lo_open=True), help="simulated seconds per fleet run")
    p.set_defaults(fn=cmd_study)
