"""The layout is checked, not only described: the layered import contract (import-linter,
``.importlinter``), no import cycle among the project's modules (function-local imports
included), lint clean (ruff), and the tables the code can print match the README."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PACKAGES = ("fleet", "positioning", "target")


def test_layered_import_contract():
    r = subprocess.run([str(BIN / "lint-imports"), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout


def test_the_command_line_starts_without_the_heavy_scipy_modules():
    """``python launch.py`` imports the ``fleet`` command line, and every forked node inherits
    what it imported: ``scipy.signal`` (and ``scipy.stats`` with it) took ~1 s of that, and a
    robot's resident memory 98 -> 72 MB without them (README, Performance). Only the rare
    fallback of :func:`fleet.control.l1.impulse_response` imports it, when it runs."""
    code = (
        "import sys, fleet.cli, fleet.runtime.host; print(sorted(m for m in ('scipy.signal', 'scipy.stats') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr[-2000:]


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.find_modules_directly_imported_by(w)))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_no_import_cycles_among_modules():
    graph = grimp.build_graph(*PACKAGES, include_external_packages=False, cache_dir=None)
    assert _cycles(graph) == []


def test_cycle_finder_finds_a_cycle(tmp_path, monkeypatch):
    """The check above can fail: a two-module cycle is found."""
    pkg = tmp_path / "cyc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from cyc import b  # a function-local import counts too\n")
    (pkg / "b.py").write_text("from cyc import a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    graph = grimp.build_graph("cyc", cache_dir=None)
    assert _cycles(graph) == [["cyc.a", "cyc.b"]]


@pytest.mark.parametrize("what", [["check"], ["format", "--check"]])
def test_ruff_is_clean(what):
    r = subprocess.run([str(BIN / "ruff"), *what, "--no-cache", "."], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]


def test_readme_scenario_table_matches_the_scenarios():
    """Every built-in scenario's row in the README says what ``fleet scenarios`` says:
    its robots and duration."""
    from fleet import scenario as sc

    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and cells[0].startswith("`") and cells[0].endswith("`"):
            rows[cells[0].strip("`")] = cells
    for name in sc.builtin_names():
        s = sc.load(name)
        assert name in rows, f"README's scenario table lacks {name}"
        assert rows[name][2] == str(s.run.robots), (name, rows[name])
        assert float(rows[name][3]) == s.run.duration_s, (name, rows[name])
