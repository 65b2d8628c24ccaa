"""A short coverage-guided fuzzing run over the wire's decoders (tests/fuzz_decoders.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("atheris")
HERE = Path(__file__).resolve().parent


def test_the_decoders_survive_a_short_fuzzing_run(tmp_path):
    r = subprocess.run([sys.executable, str(HERE / "fuzz_decoders.py"), "-runs=10000", "-seed=1", f"-artifact_prefix={tmp_path}/"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Done 10000 runs" in r.stderr
    assert not list(tmp_path.glob("crash-*"))
