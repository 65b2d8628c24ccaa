"""Tools that reach a running fleet (``fleet impair``, ``fleet camera``, a plug-in's tool):
finding the run and sending it a control message, with the run's ``tool`` credential."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, NamedTuple

from fleet.runtime import RunError, auth, transport


class Reach(NamedTuple):
    """How a tool reaches a run: the router's endpoint, the run id, the tool's credential and
    the CA of the router's TLS certificate (``None``: not needed)."""

    endpoint: str
    run: str
    cred: auth.Credential | None = None
    ca: Path | None = None


def find_run(
    run_dir: Path | None = None,
    connect: str | None = None,
    run: str | None = None,
    credentials: Path | None = None,
    tls_ca: Path | None = None,
) -> Reach:
    """How to reach the running fleet a tool talks to: ``connect`` and ``run``, or the
    ``run.json`` of ``run_dir``, or of the newest live run under ``runs/``; the tool's
    credential from ``credentials`` or the run's ``auth/tool.json``."""
    cred = auth.read_credential(credentials) if credentials is not None else None
    ca = auth.check_file(tls_ca, "TLS CA certificate (--tls-ca)")
    if connect and run:
        return Reach(connect, run, cred, ca)
    if run_dir is not None:
        candidates = [Path(run_dir) / "run.json"]
    else:
        candidates = sorted(Path("runs").glob("*/run.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    for path in candidates:
        try:
            info = json.loads(path.read_text())
            os.kill(int(info["launcher_pid"]), 0)
            if not info.get("router_open"):
                continue
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if cred is None and info.get("auth"):
            cred = auth.read_credential(auth.credential_path(path.parent, auth.TOOL))
        if ca is None and info.get("tls_ca"):
            ca = Path(info["tls_ca"])
        return Reach(connect or info["endpoint"], run or info["run"], cred, ca)
    where = run_dir or "runs/"
    raise RunError(f"no running fleet found in {where} (give --run-dir DIR, or --connect ENDPOINT and --run ID)")


def send(
    msg: Any,
    *,
    run_dir: Path | None,
    connect: str | None,
    run: str | None,
    at_s: float | None,
    credentials: Path | None = None,
    tls_ca: Path | None = None,
) -> tuple[str, str]:
    """Send a control message to a running fleet; its (endpoint, run id). :class:`RunError`
    if no run is found or its router cannot be reached (or refuses the credential)."""
    r = find_run(run_dir, connect, run, credentials, tls_ca)
    try:
        transport.send_control(msg, connect=r.endpoint, run=r.run, at_s=at_s, cred=r.cred, ca=r.ca)
    except Exception as exc:  # zenoh.ZError: the router is gone, or refused us
        raise RunError(
            f"cannot reach {r.endpoint}: {transport.error_text(exc)} (is the run still going, and are its credentials right?)"
        ) from None
    return r.endpoint, r.run
