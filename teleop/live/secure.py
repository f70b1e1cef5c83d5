"""``teleop secure``: certificates, credentials and Zenoh configs so that strangers cannot drive the slave.

It writes into OUT a private CA, one certificate per process (channel,
master, slave, and "operator" for the supervisor and ``teleop link``),
a user/password dictionary, and one Zenoh JSON5 config per process:

- the channel (the router) listens on TLS only, with mutual TLS (a client
  needs a certificate signed by this CA), and user/password authentication;
- an access-control list on the router (default deny) lets each process put
  only on its own topics: the master on ``m2s/raw`` and its status, the slave
  on ``s2m/raw`` and its status; the operator may query (origin, link) and
  watch, but not put; the delayed topics are the channel's alone.

``teleop run --secure OUT`` uses them; on two hosts, copy OUT's files to the
other host (keep the keys private) and pass ``--zenoh-config OUT/<name>.json5``.
"""

from __future__ import annotations

import argparse
import json
import secrets
import shutil
import subprocess
import sys
from pathlib import Path

from common.runtime.zsession import DEFAULT_RETRY

NAMES = ("channel", "master", "slave", "operator")
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]  # fmt: skip
OBSERVE = ["declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
           "declare_liveliness_subscriber", "liveliness_query"]  # fmt: skip


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("secure", help="generate TLS certificates, credentials and Zenoh configs for a secured run",
                       description="Write a CA, per-process certificates and keys, a password file and per-process "
                       "Zenoh configs (mTLS, user/password, ACL) into OUT.")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write (created)")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME_OR_IP",
        help="extra DNS name or IP the channel is reached at (repeatable; localhost and 127.0.0.1 are always included)",
    )
    p.add_argument("--days", type=int, default=30, help="certificate lifetime (default: 30)")  # fmt: skip


def _openssl(*args: str, cwd: Path) -> None:
    r = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {r.stderr.strip()[-400:]}")


def _san(hosts: list[str]) -> str:
    import ipaddress

    parts = []
    for h in ["localhost", "127.0.0.1", *hosts]:
        try:
            ipaddress.ip_address(h)
            parts.append(f"IP:{h}")
        except ValueError:
            parts.append(f"DNS:{h}")
    return ",".join(dict.fromkeys(parts))


def _acl(users: dict[str, str]) -> dict:
    own = {"master": ["teleop/*/m2s/raw", "teleop/*/status/master"],
           "slave": ["teleop/*/s2m/raw", "teleop/*/status/slave"]}  # fmt: skip
    rules = [
        # everyone known may observe (subscribe, query, liveliness) and receive what it subscribed to
        {"id": "observe", "permission": "allow", "flows": ["ingress", "egress"], "messages": OBSERVE,
         "key_exprs": ["teleop/**", "@/**"]},
        {"id": "receive", "permission": "allow", "flows": ["egress"], "messages": ["put", "delete"],
         "key_exprs": ["teleop/**"]},
        {"id": "master-puts", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": own["master"]},
        {"id": "slave-puts", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": own["slave"]},
    ]  # fmt: skip
    subjects = [{"id": n, "usernames": [n]} for n in ("master", "slave", "operator")]
    policies = [
        {"rules": ["observe", "receive", "master-puts"], "subjects": ["master"]},
        {"rules": ["observe", "receive", "slave-puts"], "subjects": ["slave"]},
        {"rules": ["observe", "receive"], "subjects": ["operator"]},
    ]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def generate(out: Path, hosts: list[str], days: int = 30) -> dict[str, Path]:
    """Write everything; return the config path per process name. Raises RuntimeError."""
    if shutil.which("openssl") is None:
        raise RuntimeError("openssl is needed to make the certificates (apt-get install openssl)")
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
             "-days", str(days), "-subj", "/CN=teleop-run-ca", cwd=out)  # fmt: skip
    ext = out / "ext.cnf"
    ext.write_text(f"subjectAltName={_san(hosts)}\nextendedKeyUsage=serverAuth,clientAuth\n"
                   "basicConstraints=CA:FALSE\n")  # fmt: skip
    for n in NAMES:
        _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{n}.key", "-out", f"{n}.csr",
                 "-subj", f"/CN={n}", cwd=out)  # fmt: skip
        _openssl("x509", "-req", "-in", f"{n}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                 "-out", f"{n}.pem", "-days", str(days), "-extfile", "ext.cnf", cwd=out)  # fmt: skip
        (out / f"{n}.csr").unlink()
    users = {n: secrets.token_urlsafe(18) for n in NAMES}
    (out / "users.txt").write_text("".join(f"{n}:{pw}\n" for n, pw in users.items()))
    for f in out.glob("*.key"):
        f.chmod(0o600)
    (out / "users.txt").chmod(0o600)
    paths = {}
    ca = str(out / "ca.pem")
    for n in NAMES:
        tls: dict = {"root_ca_certificate": ca}
        conf: dict = {"transport": {"auth": {"usrpwd": {"user": n, "password": users[n]}}}}
        if n == "channel":
            tls.update(listen_certificate=str(out / "channel.pem"), listen_private_key=str(out / "channel.key"),
                       enable_mtls=True)  # fmt: skip
            conf["transport"]["auth"]["usrpwd"]["dictionary_file"] = str(out / "users.txt")
            conf["access_control"] = _acl(users)
        else:
            tls.update(connect_certificate=str(out / f"{n}.pem"), connect_private_key=str(out / f"{n}.key"),
                       enable_mtls=True)  # fmt: skip
        conf["transport"]["link"] = {"tls": tls}
        if n != "channel":
            conf["connect"] = {"retry": DEFAULT_RETRY}
        p = out / f"{n}.json5"
        p.write_text(json.dumps(conf, indent=2) + "\n")
        p.chmod(0o600)
        paths[n] = p
    return paths


def main(args: argparse.Namespace) -> int:
    try:
        paths = generate(args.out, args.host, args.days)
    except (RuntimeError, OSError) as err:
        print(f"teleop secure: {err}", file=sys.stderr)
        return 1
    print(f"teleop secure: wrote a CA, certificates, users.txt and {', '.join(p.name for p in paths.values())} "
          f"into {args.out}; run with: teleop run --secure {args.out}")  # fmt: skip
    return 0
