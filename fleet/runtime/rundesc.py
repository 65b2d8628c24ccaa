"""The run description of a split run (:mod:`fleet.runtime.multihost`): what the router side
answers on :data:`fleet.wire.keys.RUN_INFO` (:func:`describe`, :func:`serve`), how the
connecting side asks for it without opening a Zenoh session in its own process
(:func:`fetch`), and how it checks what it got (:func:`parse`: format, project version,
message codec, scenario, robot ids)."""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import logging
import math
import os
import re
import select
import signal
import sys
import time
from collections.abc import Callable, Iterable
from importlib import metadata
from typing import Any

import zenoh

from fleet import plugins
from fleet import scenario as sc
from fleet.runtime import RunError, die_with_parent, transport
from fleet.runtime.children import zenoh_threads
from fleet.wire import keys
from fleet.wire import messages as m

log = logging.getLogger("fleet.runtime.rundesc")

KIND = "fleet-run-description"
FORMAT = 1  # of the description; a reader refuses any other
QUERY_S = 2.0  # one query's timeout
_RUN_ID = re.compile(r"[A-Za-z0-9_.\-]+")


# ----------------------------------------------------------------------------- versions


def project_version() -> str:

    try:
        return metadata.version("fleet-emulator")
    except metadata.PackageNotFoundError:
        return "unknown"


def codec_fingerprint() -> str:
    """A hash of the message registry: type ids, names, topics, field names and types."""
    plugins.load()  # both sides must see the same registry
    rows = [
        [cls.TYPE, cls.__name__, cls.TOPIC, [[f.name, str(f.type)] for f in dataclasses.fields(cls)]]
        for cls in m.registered_types()
    ]
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()[:16]


def versions() -> dict[str, Any]:

    return {"fleet": project_version(), "codec": m.VERSION, "codec_sha": codec_fingerprint()}


# ----------------------------------------------------------------------------- the description


@dataclasses.dataclass(frozen=True)
class RunInfo:
    """A parsed, checked run description."""

    run: str
    clock: str
    rate: float
    seed: int
    s: Any  # fleet.scenario.Scenario
    scenario: dict[str, Any]  # as sent (fleet.scenario.to_dict)
    router_ids: tuple[int, ...]  # the robots the router side runs itself
    remote_ids: tuple[int, ...]  # the robots it waits for
    started: bool  # tick 0 has gone: too late to join
    secret: str  # the run's signing key (hex): the connecting side's nodes sign with it too (only
    # the connecting side's ``remote`` user may ask for the description: fleet.runtime.auth.acl)


def describe(
    *,
    run: str,
    s: Any,
    seed: int,
    clock: str,
    rate: float,
    router_ids: Iterable[int],
    remote_ids: Iterable[int],
    started: bool,
    secret: str = "",
) -> bytes:
    """The run description the router side answers with (versioned JSON)."""

    return json.dumps(
        {
            "kind": KIND,
            "format": FORMAT,
            **versions(),
            "run": run,
            "clock": clock,
            "rate": rate,
            "seed": seed,
            "robots": s.run.robots,
            "router_robot_ids": sorted(router_ids),
            "remote_robot_ids": sorted(remote_ids),
            "started": started,
            "secret": secret,
            "scenario": sc.to_dict(s),
        }
    ).encode()


def parse(payload: bytes, where: str) -> RunInfo:
    """Check a description from ``where``; a one-line :class:`fleet.runtime.RunError` if it is
    not one, is of another version, or does not hold together."""

    def bad(why: str) -> Exception:
        return RunError(f"{where} sent a malformed run description ({why})")

    try:
        d = json.loads(payload)
    except (ValueError, UnicodeDecodeError):
        raise bad("not JSON") from None
    if not isinstance(d, dict) or d.get("kind") != KIND:
        raise bad("not a fleet run description")
    if d.get("format") != FORMAT:
        raise RunError(
            f"{where} speaks run description format {d.get('format')!r}, this side {FORMAT}: "
            "install the same fleet version on both sides"
        )
    mine = versions()
    theirs = {k: d.get(k) for k in mine}
    if theirs != mine:
        raise RunError(
            f"version mismatch: the router side runs fleet {theirs['fleet']} (message codec "
            f"{theirs['codec']}/{theirs['codec_sha']}), this side fleet {mine['fleet']} "
            f"({mine['codec']}/{mine['codec_sha']}): install the same version on both sides"
        )

    def field(name: str, ok: Callable[[Any], bool]) -> Any:
        v = d.get(name)
        if not ok(v):
            raise bad(f"bad '{name}': {str(v)[:40]!r}")
        return v

    is_int = lambda v: isinstance(v, int) and not isinstance(v, bool)  # noqa: E731
    is_ids = lambda v: isinstance(v, list) and all(is_int(i) for i in v)  # noqa: E731
    run = field("run", lambda v: isinstance(v, str) and _RUN_ID.fullmatch(v) is not None)
    clock = field("clock", lambda v: v in ("lockstep", "realtime"))
    rate = field("rate", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0)
    seed = field("seed", is_int)
    robots = field("robots", is_int)
    router_ids = field("router_robot_ids", is_ids)
    remote_ids = field("remote_robot_ids", is_ids)
    started = field("started", lambda v: isinstance(v, bool))
    secret = field("secret", lambda v: isinstance(v, str) and re.fullmatch(r"([0-9a-f]{2})*", v) is not None)
    data = field("scenario", lambda v: isinstance(v, dict))
    try:
        s = sc.from_dict(data)
    except sc.ScenarioError as exc:
        raise bad(f"its scenario: {exc}") from None
    except (TypeError, ValueError, AttributeError):
        raise bad("its scenario is not a scenario table") from None
    if sc.to_dict(s) != data:  # a key this side fills with a default: another schema
        raise bad("its scenario does not match this side's scenario schema")
    if robots != s.run.robots or sorted(router_ids + remote_ids) != list(range(robots)):
        raise bad("its robot ids do not partition the fleet")
    return RunInfo(run, clock, float(rate), seed, s, data, tuple(router_ids), tuple(remote_ids), started, secret)


def serve(session: Any, launcher: Any) -> list[Any]:
    """Router side: answer run-description queries and declare the launcher alive. Keep the
    returned declarations referenced while the session is open."""

    router_ids = [c.index for c in launcher.children if c.vehicle and not c.remote]

    def on_query(query: Any) -> None:  # on a Zenoh thread
        try:
            query.reply(
                keys.RUN_INFO,
                describe(
                    run=launcher.run_id,
                    s=launcher.s,
                    seed=launcher.seed,
                    clock=launcher.clock,
                    rate=launcher.rate,
                    router_ids=router_ids,
                    remote_ids=launcher.remote_ids,
                    started=launcher.t_first is not None,
                    secret=launcher.secret.hex(),
                ),
            )
        except Exception:  # never into Zenoh's thread
            log.exception("could not answer a run-description query")

    return [
        session.declare_queryable(keys.RUN_INFO, on_query),
        session.liveliness().declare_token(keys.liveliness_key(launcher.run_id, keys.LAUNCHER)),
    ]


# ----------------------------------------------------------------------------- fetching it


def _fetch(endpoint: str, timeout_s: float, cred: Any = None, ca_pem: str | None = None) -> dict[str, Any]:
    """Query the router at ``endpoint`` for the description, retrying for ``timeout_s``;
    also list the run's live nodes. ``{"payload": base64, "alive": [names]}`` or ``{"error": msg}``."""

    deadline = time.monotonic() + timeout_s
    try:
        session = transport.open_session(transport.client_config([endpoint], cred, ca_pem=ca_pem), timeout_s=timeout_s)
    except zenoh.ZError:
        why = (
            "is the router side running, and is --join its join.json?"
            if cred is not None
            else "is the router side running? give --join FILE, its join.json"
        )
        return {"error": f"no router answers at {endpoint} or it refused this side (waited {timeout_s:g} s; {why})"}
    with transport.closing(session):
        payload = None
        while payload is None:
            left = deadline - time.monotonic()
            for rep in session.get(keys.RUN_INFO, timeout=max(0.2, min(QUERY_S, left))):
                if rep.ok is not None:
                    payload = rep.ok.payload.to_bytes()
                    break
            if payload is None:
                if time.monotonic() >= deadline:
                    return {
                        "error": f"the router at {endpoint} does not describe a fleet run "
                        f"(no answer on {keys.RUN_INFO} within {timeout_s:g} s)"
                    }
                time.sleep(0.2)
        alive: list[str] = []
        try:
            run = json.loads(payload)["run"]
            if isinstance(run, str) and _RUN_ID.fullmatch(run):
                for rep in session.liveliness().get(keys.liveliness_pattern(run), timeout=QUERY_S):
                    if rep.ok is not None:
                        alive.append(keys.node_from_liveliness(run, str(rep.ok.key_expr)))
        except (ValueError, KeyError, TypeError):
            pass  # parse() says what is wrong with it
    return {"payload": base64.b64encode(payload).decode(), "alive": alive}


def _fetch_forked(
    endpoint: str, timeout_s: float, stopped: Callable[[], bool], cred: Any = None, ca_pem: str | None = None
) -> dict[str, Any] | None:
    """:func:`_fetch` in a short-lived forked helper, so that this process opens no Zenoh
    session before it forks its robots (a fork after ``zenoh.open`` hangs, even once the
    session is closed). None if ``stopped()`` became true meanwhile."""

    r, w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the helper: never returns
        try:
            os.close(r)
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_DFL)
            die_with_parent(parent)
            try:
                res = _fetch(endpoint, timeout_s, cred, ca_pem)
            except Exception as exc:
                res = {"error": f"cannot query {endpoint}: {transport.error_text(exc)}"}
            view = memoryview(json.dumps(res).encode())
            while view:
                view = view[os.write(w, view) :]
        finally:
            os._exit(0)
    os.close(w)
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s + 20.0
    done = False
    try:
        while not stopped():
            if time.monotonic() > deadline:
                return {"error": f"no answer from {endpoint} within {timeout_s:g} s"}
            ready, _, _ = select.select([r], [], [], 0.2)
            if ready:
                b = os.read(r, 1 << 16)
                if not b:
                    done = True
                    break
                chunks.append(b)
        if not done:
            return None
    finally:
        os.close(r)
        if not done:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        os.waitpid(pid, 0)
    try:
        return json.loads(b"".join(chunks))
    except ValueError:
        return {"error": f"cannot query {endpoint}: the query helper failed"}


def fetch(
    endpoint: str,
    timeout_s: float,
    stopped: Callable[[], bool] = lambda: False,
    cred: Any = None,
    ca_pem: str | None = None,
) -> tuple[bytes, list[str]] | None:
    """(description bytes, names of the run's live nodes) from the router at ``endpoint``; a
    one-line :class:`RunError` if none answers in ``timeout_s``; None if ``stopped()`` meanwhile.
    ``cred``: the connecting side's credential; ``ca_pem``: the router's CA certificate."""
    if zenoh_threads():
        res = _fetch(endpoint, timeout_s, cred, ca_pem)
    else:
        res = _fetch_forked(endpoint, timeout_s, stopped, cred, ca_pem)
    if res is None:
        return None
    if "error" in res:
        raise RunError(res["error"])
    return base64.b64decode(res["payload"]), list(res.get("alive", []))
