"""Only the run's processes speak: authentication at the router, access control by user,
the credential files, TLS, and the command line's one-line errors for bad paths."""

from __future__ import annotations

import json
import stat
import subprocess
import threading
import time

import pytest
import zenoh
from procs import LAUNCH, client_of
from test_runtime_process import launched

from fleet.runtime import auth
from fleet.runtime import transport as tr
from fleet.wire import keys

MARK = b"forged-by-robot-0"


def _refused(conf: zenoh.Config) -> bool:
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        return True
    session.close()
    return False


def test_credentials_are_per_process_files_of_mode_0600(tmp_path):
    with launched(tmp_path, "--robots", "2", "--duration-s", "1", "--no-record") as run:
        assert run.wait() == 0, run.err()
    d = run.dir / auth.AUTH_DIR
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    files = sorted(p.name for p in d.iterdir())
    assert files == ["positioning.json", "robot-0.json", "robot-1.json", "router.dict", "target.json", "tool.json"]
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in d.iterdir())
    passwords = {auth.read_credential(p).password for p in d.glob("*.json")}
    assert len(passwords) == 5  # one each
    info = json.loads((run.dir / "run.json").read_text())
    assert info["auth"] is True and info["access_control"] is True and info["tls_ca"] is None


@pytest.mark.parametrize("access_control", [True, False])
def test_only_authenticated_clients_connect_and_a_robot_puts_only_under_its_own_keys(tmp_path, access_control):
    """A client without credentials, or with a wrong password, is refused at the handshake.
    Robot 0's credential may put under robot 0's keys (its payload reaches a listener) but
    not under robot 1's, the clock's, a control key or a tool's request (delivered 0 times);
    with ``--no-access-control`` the same puts all arrive."""
    off = () if access_control else ("--no-access-control",)
    with launched(tmp_path, "--robots", "2", "--duration-s", "3000", "--no-record", *off) as run:
        info = run.info()
        ep, rid = info["endpoint"], info["run"]
        assert _refused(tr.client_config([ep]))
        wrong = auth.Credential("robot-0", "not-its-password")
        assert _refused(tr.client_config([ep], wrong))
        heard: list[str] = []
        lock = threading.Lock()

        def hear(sample: zenoh.Sample) -> None:
            if sample.payload.to_bytes() == MARK:
                with lock:
                    heard.append(str(sample.key_expr).removeprefix(f"fleet/{rid}/"))

        forged = [
            "robot/1/truth",
            "robot/1/sim/0_0",
            keys.CLOCK_TICK,
            "clock/done/3",
            keys.IMPAIR,
            keys.request_topic(keys.IMPAIR),
        ]
        own = ["robot/0/truth", "clock/done/2"]
        with tr.open_session(client_of(run.dir)) as listener, tr.open_session(client_of(run.dir, "robot-0")) as robot:
            sub = listener.declare_subscriber(f"fleet/{rid}/**", hear)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:  # until the listener's subscription has reached the router
                robot.put(tr.key(rid, "robot/0/probe"), MARK)
                time.sleep(0.1)
                with lock:
                    if heard:
                        break
            for _ in range(5):
                for topic in forged + own:
                    robot.put(tr.key(rid, topic), MARK)
            time.sleep(1.0)
            robot.put(tr.key(rid, "robot/0/probe"), MARK)  # a last one, behind the others on the same link
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                with lock:
                    done = all(heard.count(t) == 5 for t in own + ([] if access_control else forged))
                    if heard.count("robot/0/probe") >= 2 and done:
                        break
                time.sleep(0.05)
            sub.undeclare()
        with lock:
            got = list(heard)
    assert all(got.count(t) == 5 for t in own), got
    if access_control:
        assert [t for t in got if t in forged] == []
    else:
        assert all(got.count(t) == 5 for t in forged), got


def test_an_unauthenticated_tool_is_refused_and_the_run_goes_on(tmp_path):
    with launched(tmp_path, "--robots", "2", "--duration-s", "2", "--no-record") as run:
        info = run.info()
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({"user": auth.TOOL, "password": "guess"}))
        r = subprocess.run(
            LAUNCH[:1]
            + ["-m", "fleet.cli", "impair", "--loss", "0.5", "--connect", info["endpoint"], "--run", info["run"]]
            + ["--credentials", str(bad)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert run.wait() == 0, run.err()
        summ = run.summary()
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "cannot reach" in r.stderr and "Traceback" not in r.stderr
    assert summ["live_changes"] == 0


def _one_line(r: subprocess.CompletedProcess[str], words: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize(
    "argv, words",
    [
        (
            ["run", "--listen", "tls/127.0.0.1:7447", "--tls-cert", "/nonexistent.pem", "--tls-key", "/k", "--tls-ca", "/c"],
            "cannot read the TLS certificate",
        ),
        (
            ["run", "--listen", "tls/127.0.0.1:7447", "--tls-cert", "{bad}", "--tls-key", "{bad}", "--tls-ca", "{bad}"],
            "is not a PEM file",
        ),
        (["run", "--listen", "tls/127.0.0.1:7447", "--tls-cert", "{pem}", "--tls-key", "{pem}"], "--tls-cert needs --tls-ca"),
        (["run", "--listen", "tcp/127.0.0.1:7447", "--no-access-control"], "keeps access control on"),
        (
            ["run", "--connect", "tcp/127.0.0.1:7447", "--robot-ids", "1", "--join", "/nonexistent.json"],
            "cannot read the join file",
        ),
        (["run", "--connect", "tcp/127.0.0.1:7447", "--robot-ids", "1", "--join", "{bad}"], "is not a join file"),
        (["run", "--connect", "tls/127.0.0.1:7447", "--robot-ids", "1"], "is a TLS endpoint: give --join"),
        (
            ["impair", "--loss", "0.1", "--connect", "tcp/127.0.0.1:7447", "--run", "x", "--credentials", "/nonexistent.json"],
            "cannot read the credentials",
        ),
        (
            ["impair", "--loss", "0.1", "--connect", "tcp/127.0.0.1:7447", "--run", "x", "--credentials", "{bad}"],
            "not a credentials file",
        ),
    ],
)
def test_bad_credential_and_certificate_paths_are_one_line_and_exit_2(tmp_path, argv, words):
    bad = tmp_path / "bad.txt"
    bad.write_text("hello\n")
    pem = tmp_path / "x.pem"
    pem.write_text("-----BEGIN CERTIFICATE-----\n")
    argv = [a.replace("{bad}", str(bad)).replace("{pem}", str(pem)) for a in argv]
    r = subprocess.run(LAUNCH[:1] + ["-m", "fleet.cli", *argv], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    _one_line(r, words)
    assert not (tmp_path / "runs").exists()


def test_the_access_control_denies_by_default_and_names_every_participant():
    speakers = [auth.node_speaker("robot/3", 5, 3), auth.node_speaker("target", 0, None), auth.tool_speaker()]
    acl = auth.acl("r", speakers)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    puts = {
        p["subjects"][0]: [r for r in acl["rules"] if r["id"] in p["rules"] and r["messages"] == ["put"]] for p in acl["policies"]
    }
    users = {s["id"]: s["usernames"] for s in acl["subjects"]}
    by_user = {users[sid][0]: [k for r in rules for k in r["key_exprs"]] for sid, rules in puts.items()}
    assert by_user == {
        "robot-3": ["fleet/r/robot/3/**", "fleet/r/clock/done/5", "fleet/r/runtime/5/report"],
        "target": ["fleet/r/target/**", "fleet/r/clock/done/0", "fleet/r/runtime/0/report"],
        "tool": ["fleet/r/request/control/**"],
    }
    assert not any("clock/tick" in k or k.endswith("control/impair") for ks in by_user.values() for k in ks)


def test_a_node_declares_only_its_own_liveliness_token(tmp_path):
    """Robot 0 cannot pass for robot 1 or the launcher in the supervisor's eyes: the router
    drops those tokens; its own one, declared last on the same link, arrives."""
    speakers = [auth.node_speaker("robot/0", 2, 0), auth.node_speaker("robot/1", 3, 1)]
    creds = auth.new_credentials(sp.user for sp in speakers)
    ep = tr.free_endpoint()
    conf = tr.router_config([ep], auth.write_dictionary(tmp_path, creds.values()), auth.acl("r", speakers))
    seen: list[str] = []
    with tr.open_session(conf, timeout_s=0.0) as router:
        sub = router.liveliness().declare_subscriber("fleet/r/alive/**", lambda s: seen.append(str(s.key_expr)))
        with tr.open_session(tr.client_config([ep], creds["robot-0"])) as robot:
            tokens = [robot.liveliness().declare_token(keys.liveliness_key("r", n)) for n in ("robot/1", "launcher", "robot/0")]
            deadline = time.monotonic() + 30
            while "fleet/r/alive/robot/0" not in seen and time.monotonic() < deadline:
                time.sleep(0.02)
            for t in tokens:
                t.undeclare()
        sub.undeclare()
    assert seen[:1] == ["fleet/r/alive/robot/0"] and "fleet/r/alive/robot/1" not in seen and "fleet/r/alive/launcher" not in seen
