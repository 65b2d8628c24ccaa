"""Who may speak on a run's fabric: credentials, the router's access control, TLS.

Every process of a run authenticates to the router with a user name and password of its own
(Zenoh's ``usrpwd``), generated per run by the launcher: ``<run-dir>/auth/<user>.json``
(mode 0600, in a directory of mode 0700) for each node, ``tool`` for the live tools
(``fleet impair``, ``fleet camera``) and, in a split run, ``remote`` for the connecting
side's own sessions; the router reads ``auth/router.dict``. A client without a valid
password is refused at the handshake.

The router's access control (:func:`acl`) then allows, by user name, only what each one
needs: every participant may subscribe and hear the run's keys; a node may put only under
its own topics (:func:`fleet.wire.keys.own_topics`: robot ``i`` under ``robot/i/**``, its
``Done`` and its report) and declare only its own liveliness token; a tool may put only
requests (:data:`fleet.wire.keys.TOOL_PUTS`); nobody may put on the clock's or the control
topics but the launcher, which is the router itself (its own session is not filtered).
Everything else is denied.

A split run's router side (``--listen tls/...``) gets a certificate from a CA made for the
run (:func:`new_ca`), or the ones given on the command line; the connecting side receives
the CA and its robots' credentials in ``join.json`` (:func:`write_join`, :func:`read_join`).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fleet.runtime import RunError
from fleet.wire import keys

AUTH_DIR = "auth"  # in the run directory
DICTIONARY = "router.dict"  # the router's user:password lines
TOOL = "tool"  # the live tools' user
REMOTE = "remote"  # the connecting side's own sessions (description, liveliness)
JOIN = "join.json"  # what a connecting side needs: credentials of the remote robots, the CA
JOIN_KIND = "fleet-join"
PASSWORD_BYTES = 24  # 192 bits, new for every run
CA_DAYS = 30  # a run's CA and certificate are valid this long

# what every participant may do on the run's keys, and what the router may send it
_READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_EGRESS = [
    "put",
    "delete",
    "query",
    "reply",
    "declare_subscriber",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


@dataclass(frozen=True)
class Credential:
    """A user name and password for the run's router."""

    user: str
    password: str


@dataclass(frozen=True)
class Speaker:
    """A participant of the run as the access control sees it: its user, the topic patterns
    it may put on, the liveliness name it may declare (``None``: none), and whether it may
    query the run description."""

    user: str
    puts: tuple[str, ...]
    alive: str | None = None
    describe: bool = False


def user_of(node: str) -> str:
    """The user name of a node (``robot/3`` -> ``robot-3``)."""
    return node.replace("/", "-")


def node_speaker(node: str, nid: int, robot_id: int | None) -> Speaker:
    """What node ``node`` may say (``robot_id``: a vehicle's index)."""
    return Speaker(user_of(node), keys.own_topics(node, nid, robot_id), node)


def tool_speaker() -> Speaker:
    return Speaker(TOOL, keys.TOOL_PUTS)


def remote_speaker() -> Speaker:
    return Speaker(REMOTE, (), describe=True)


def new_credentials(users: Iterable[str]) -> dict[str, Credential]:
    """A fresh random password for each user."""
    return {u: Credential(u, secrets.token_urlsafe(PASSWORD_BYTES)) for u in users}


# ----------------------------------------------------------------------------- files


def _private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` with mode 0600 (atomically, replacing it)."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    tmp.replace(path)


def auth_dir(run_dir: Path) -> Path:
    d = run_dir / AUTH_DIR
    d.mkdir(mode=0o700, exist_ok=True)
    return d


def credential_path(run_dir: Path, user: str) -> Path:
    return run_dir / AUTH_DIR / f"{user}.json"


def write_credentials(run_dir: Path, creds: Iterable[Credential]) -> None:
    """One ``auth/<user>.json`` per credential, mode 0600."""
    d = auth_dir(run_dir)
    for c in creds:
        _private(d / f"{c.user}.json", json.dumps({"user": c.user, "password": c.password}) + "\n")


def write_dictionary(run_dir: Path, creds: Iterable[Credential]) -> Path:
    """The router's ``auth/router.dict`` (``user:password`` lines), mode 0600; its path."""
    path = auth_dir(run_dir) / DICTIONARY
    _private(path, "".join(f"{c.user}:{c.password}\n" for c in creds))
    return path


def read_credential(path: Path) -> Credential:
    """A credential file (``{"user": ..., "password": ...}``); a one-line :class:`RunError` if
    it cannot be read or is not one."""
    try:
        d = json.loads(Path(path).read_text())
    except OSError as exc:
        raise RunError(f"cannot read the credentials {path}: {exc.strerror}") from None
    except (ValueError, UnicodeDecodeError):
        raise RunError(f"{path} is not a credentials file (not JSON)") from None
    ok = isinstance(d, dict) and all(isinstance(d.get(k), str) and d[k] and ":" not in d[k] for k in ("user", "password"))
    if not ok:
        raise RunError(f"{path} is not a credentials file (it needs a 'user' and a 'password')")
    return Credential(d["user"], d["password"])


# ----------------------------------------------------------------------------- access control


def acl(run: str, speakers: Iterable[Speaker]) -> dict[str, Any]:
    """The router's ``access_control`` configuration: deny by default, allow each speaker
    what it needs (see the module docstring)."""
    speakers = list(speakers)
    everyone = [keys.key(run, "**"), keys.RUN_INFO]
    rules: list[dict[str, Any]] = [
        _rule("read", _READ, "ingress", [keys.key(run, "**")]),
        _rule("hear", _EGRESS, "egress", everyone),
        _rule("describe", ["query"], "ingress", [keys.RUN_INFO]),
    ]
    subjects, policies = [], []
    for i, sp in enumerate(speakers):
        mine = ["read", "hear"] + (["describe"] if sp.describe else [])
        if sp.puts:
            rules.append(_rule(f"put-{i}", ["put"], "ingress", [keys.key(run, t) for t in sp.puts]))
            mine.append(f"put-{i}")
        if sp.alive is not None:
            rules.append(_rule(f"alive-{i}", ["liveliness_token"], "ingress", [keys.liveliness_key(run, sp.alive)]))
            mine.append(f"alive-{i}")
        subjects.append({"id": f"s-{i}", "usernames": [sp.user]})
        policies.append({"id": f"p-{i}", "rules": mine, "subjects": [f"s-{i}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _rule(rid: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": key_exprs}


# ----------------------------------------------------------------------------- TLS


@dataclass(frozen=True)
class Tls:
    """The router's TLS files: its certificate chain and key (listening side), the CA a
    client checks it against (``ca``)."""

    ca: Path | None = None
    cert: Path | None = None
    key: Path | None = None


def is_tls(endpoint: str) -> bool:
    return endpoint.startswith("tls/")


def endpoint_host(endpoint: str) -> str:
    """The host of ``proto/host:port`` (``[v6]`` without brackets; ``""`` if it has none)."""
    addr = endpoint.partition("/")[2].split("#")[0].split("?")[0]
    return addr.rpartition(":")[0].strip("[]")


def new_ca(run_dir: Path, hosts: Iterable[str]) -> Tls:
    """A CA made for this run and a router certificate it signs for ``hosts`` (IP addresses
    or DNS names): ``auth/ca.pem``, ``auth/router.pem``, ``auth/router.key`` (0600). The CA's
    own key is not kept: no other certificate can be made with it."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=CA_DAYS)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"fleet run CA {run_dir.name}")])
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    names: list[x509.GeneralName] = []
    for h in dict.fromkeys([h for h in hosts if h] or ["localhost"]):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "fleet router")]))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    d = auth_dir(run_dir)
    pem = serialization.Encoding.PEM
    _private(d / "ca.pem", ca.public_bytes(pem).decode())
    _private(d / "router.pem", cert.public_bytes(pem).decode())
    _private(
        d / "router.key",
        key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()).decode(),
    )
    return Tls(d / "ca.pem", d / "router.pem", d / "router.key")


def check_file(path: Path | None, what: str) -> Path | None:
    """``path`` if it is a readable file; a one-line :class:`RunError` if not."""
    if path is None:
        return None
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise RunError(f"cannot read the {what} {path}: {exc.strerror}") from None
    if b"-----BEGIN" not in head:
        raise RunError(f"the {what} {path} is not a PEM file")
    return Path(path).resolve()


# ----------------------------------------------------------------------------- a split run's join file


def write_join(run_dir: Path, run: str, endpoints: list[str], creds: Iterable[Credential], ca: Path | None) -> Path:
    """``join.json`` (mode 0600): what the connecting sides of a split run need to join it:
    the remote robots' and the ``remote`` credentials and the router's CA certificate."""
    d = {
        "kind": JOIN_KIND,
        "run": run,
        "endpoints": endpoints,
        "credentials": {c.user: c.password for c in creds},
        "ca_pem": ca.read_text() if ca is not None else None,
    }
    path = run_dir / JOIN
    _private(path, json.dumps(d, indent=1) + "\n")
    return path


@dataclass(frozen=True)
class Join:
    """A parsed ``join.json``."""

    run: str
    credentials: dict[str, Credential]
    ca_pem: str | None


def read_join(path: Path) -> Join:
    """A join file; a one-line :class:`RunError` if it cannot be read or is not one."""
    try:
        d = json.loads(Path(path).read_text())
    except OSError as exc:
        raise RunError(f"cannot read the join file {path}: {exc.strerror}") from None
    except (ValueError, UnicodeDecodeError):
        raise RunError(f"{path} is not a join file (not JSON)") from None
    creds = d.get("credentials") if isinstance(d, dict) else None
    ok = (
        isinstance(d, dict)
        and d.get("kind") == JOIN_KIND
        and isinstance(d.get("run"), str)
        and isinstance(creds, dict)
        and all(isinstance(u, str) and isinstance(p, str) and ":" not in u for u, p in creds.items())
        and REMOTE in creds
        and (d.get("ca_pem") is None or isinstance(d.get("ca_pem"), str))
    )
    if not ok:
        raise RunError(f"{path} is not a fleet join file (write it with the router side's run: <its run dir>/{JOIN})")
    return Join(d["run"], {u: Credential(u, p) for u, p in creds.items()}, d.get("ca_pem"))
