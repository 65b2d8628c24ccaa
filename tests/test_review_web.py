"""``fleet review RUN --web``: Rerun's web viewer on the recording, for machines without a
display, on 127.0.0.1 only; and a browser loads it when headless Chromium is installed."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from procs import LAUNCH

from fleet import scenario as sc
from fleet.recording.style import arena_bounds

ROOT = Path(__file__).resolve().parents[1]


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, ValueError, IndexError):
                pass
    return out


def _listening(pids: list[int]) -> list[str]:
    """The local addresses (hex, as /proc/net shows them) the processes listen on."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            pass
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:  # LISTEN
                out.append(f[1].split(":")[0])
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("rec")
    r = subprocess.run([*LAUNCH, "--transport", "inproc", "--robots", "3", "--duration-s", "2", "--out", str(d / "run")],
                       capture_output=True, text=True, cwd=d, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return d / "run"


@pytest.mark.slow
def test_the_web_viewer_serves_the_recording_on_loopback_only(recorded, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", "review", str(recorded), "--web"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    servers: list[int] = []
    try:
        url = ""
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not url:
            line = proc.stdout.readline()
            if line.startswith("web viewer: "):
                url = line.split(": ", 1)[1].strip()
            assert line or proc.poll() is None, proc.stderr.read()
        assert url.startswith("http://127.0.0.1:")
        page = urllib.request.urlopen(url.split("/?")[0] + "/", timeout=10).read().decode(errors="replace")
        assert "<html" in page.lower()
        servers = _children(proc.pid)
        addrs = _listening(servers)
        assert addrs and set(addrs) == {"0100007F"}, addrs  # 127.0.0.1, nothing else
        if shutil.which("chromium"):
            shot = tmp_path / "viewer.png"
            subprocess.run(["chromium", "--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=angle",
                            "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
                            "--no-first-run", f"--user-data-dir={tmp_path / 'chrome'}", "--window-size=1280,800",
                            "--virtual-time-budget=20000", f"--screenshot={shot}", url],
                           capture_output=True, timeout=120)  # fmt: skip
            assert shot.exists() and shot.stat().st_size > 10_000
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        time.sleep(0.5)
        assert not [
            p for p in servers if Path(f"/proc/{p}").exists() and "Z" not in Path(f"/proc/{p}/stat").read_text().split()[2]
        ]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for p in servers:  # the rerun server runs in its own session: gone with a failure too
            try:
                if b"--serve-web" in Path(f"/proc/{p}/cmdline").read_bytes():  # still it, not a reused pid
                    os.kill(p, signal.SIGKILL)
            except OSError:
                pass


def test_the_arena_view_keeps_the_whole_run_in_frame():
    """The default frame holds the start box and every point of the target's path (the flock
    ends around the target, not at the start box)."""
    s = sc.load("ch4-flock-30")
    (x0, x1), (y0, y1) = arena_bounds(s)
    assert x0 < s.arena.init_x_m[0] and x1 > s.target.start_xy_m[0] + s.target.speed_mps * s.run.duration_s
    assert y0 < s.arena.init_y_m[0] and y1 > s.arena.init_y_m[1]
