"""Zenoh settings for a secure swarm: mutual TLS and per-key access control.

A certificate directory (written by ``swarm certs``) holds::

    DIR/ca.pem                 the swarm's CA certificate (every process trusts only it)
    DIR/ca.key                 the CA's key: needed only to issue more certificates; keep it off the robots
    DIR/<name>.pem, <name>.key one certificate and key per identity, CN = <name>:
                               coordinator, recorder, launcher, router, replay, viewer, and one per robot id

Every link is TLS with both sides authenticated by the CA; nothing else is
accepted (``transport/link/protocols = ["tls"]``). Access control is enforced by
every receiver on what it lets in (ingress), keyed by the certificate common
name of the peer at the other end of the link, so a process that disables its
own rules still cannot get a forged message into anyone else's session:

    robot <id>    may put  swarm/<run>/robot/<id>/**, swarm/<run>/event/<id>;
                  token    swarm/<run>/alive/robot/<id>
    coordinator   may put  swarm/<run>/coordinator/targets, swarm/<run>/event/coordinator;
                  token    swarm/<run>/alive/coordinator
    recorder      may put  swarm/<run>/event/recorder; token swarm/<run>/alive/recorder
    viewer        may put  swarm/<run>/event/viewer (its "ready"); otherwise it only subscribes
    launcher      subscribes only (it is the hub)
    replay        may put  anything under swarm/<run>/** (an operator tool: its key is a master key)
    router        anything under swarm/<run>/** (it relays, and filters its clients by these same rules)

and every identity may subscribe (and watch liveliness) anywhere under
``swarm/<run>/**``. Everything else, including any other common name, is
denied. Egress uses the same table for this process's own identity, so a bug
that publishes on someone else's key fails locally too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from swarm.domain.errors import SwarmError
from transport import keys

__all__ = [
    "ROLES",
    "SecureConfig",
    "SecurityError",
    "ca_path",
    "cert_path",
    "key_path",
    "robot_identities",
    "publish_rights",
    "access_control",
    "tls_settings",
    "settings",
]

# Identities that are not robots; a robot id may not take one of these names.
ROLES = ("coordinator", "recorder", "launcher", "router", "replay", "viewer")

_SUBSCRIBE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]


class SecurityError(SwarmError):
    """A certificate directory or identity that cannot be used for a secure swarm."""


def ca_path(cert_dir: Path) -> Path:
    return Path(cert_dir) / "ca.pem"


def cert_path(cert_dir: Path, name: str) -> Path:
    return Path(cert_dir) / f"{name}.pem"


def key_path(cert_dir: Path, name: str) -> Path:
    return Path(cert_dir) / f"{name}.key"


def robot_identities(cert_dir: Path) -> tuple[str, ...]:
    """The robot ids whose certificates are in ``cert_dir`` (every ``<id>.pem`` that is not a role or the CA)."""
    try:
        names = sorted(p.stem for p in Path(cert_dir).glob("*.pem"))
    except OSError as exc:
        raise SecurityError(f"--secure {cert_dir}: cannot list: {exc}") from exc
    return tuple(n for n in names if n != "ca" and n not in ROLES and keys.valid_name(n))


@dataclass(frozen=True)
class SecureConfig:
    """Who this process is in a secure swarm, and whom it admits.

    name: the identity (certificate CN) this process presents: a role in
    :data:`ROLES` or a robot id. robots: the robot ids admitted to publish their
    own keys (default: every robot certificate in ``cert_dir``).
    """

    cert_dir: Path
    name: str
    run_id: str
    robots: tuple[str, ...] = field(default=())

    @classmethod
    def load(cls, cert_dir: Path, name: str, run_id: str, *, robots: Sequence[str] | None = None) -> SecureConfig:
        """Check that the files this process needs exist; find the robot identities if not given."""
        cert_dir = Path(cert_dir)
        if not cert_dir.is_dir():
            raise SecurityError(f"--secure {cert_dir}: no such directory (create one with 'swarm certs {cert_dir} --robots ...')")
        for path in (ca_path(cert_dir), cert_path(cert_dir, name), key_path(cert_dir, name)):
            if not path.is_file():
                raise SecurityError(f"--secure {cert_dir}: missing {path.name}, needed by {name!r}")
        team = tuple(robots) if robots is not None else robot_identities(cert_dir)
        cfg = cls(cert_dir, name, run_id, team)
        cfg.check()
        return cfg

    def check(self) -> None:
        if not keys.valid_name(self.run_id):
            raise SecurityError(f"run id {self.run_id!r} must be 1-64 letters, digits, '-' or '_'")
        for rid in self.robots:
            if not keys.valid_name(rid) or rid in ROLES or rid == "ca":
                raise SecurityError(f"robot identity {rid!r}: must be 1-64 letters, digits, '-' or '_', and not one of {', '.join(ROLES)}, ca")
        if self.name not in ROLES and self.name not in self.robots:
            raise SecurityError(f"identity {self.name!r} is neither a role ({', '.join(ROLES)}) nor a robot with a certificate in {self.cert_dir}")


def publish_rights(name: str, run: str) -> dict[str, list[str]]:
    """What identity ``name`` may send into run ``run``: ``{message type: [key expressions]}``.

    Robots are identified by their id: call this only with a role in
    :data:`ROLES` or an admitted robot id.
    """
    space = keys.run_space(run)
    if name == "router":
        return {"put": [space], "delete": [space], "liveliness_token": [space]}
    if name == "replay":
        return {"put": [space], "delete": [space]}
    if name == "launcher":
        return {}
    if name == "coordinator":
        return {"put": [keys.targets(run), keys.coverage(run), keys.event(run, name)], "liveliness_token": [keys.alive(run, name)]}
    if name == "recorder":
        return {"put": [keys.event(run, name)], "liveliness_token": [keys.alive(run, name)]}
    if name == "viewer":
        return {"put": [keys.event(run, name)]}
    return {"put": [keys.robot_space(run, name), keys.event(run, name)], "liveliness_token": [keys.alive(run, "robot", name)]}


def _rules_for(name: str, run: str, flow: str) -> list[dict[str, object]]:
    return [
        {"id": f"{flow}-{name}-{message}", "messages": [message], "flows": [flow], "permission": "allow", "key_exprs": exprs}
        for message, exprs in publish_rights(name, run).items()
    ]


def access_control(cfg: SecureConfig) -> dict[str, object]:
    """The ``access_control`` block for ``cfg.name``: default deny, allow by certificate CN.

    Ingress from each identity: its :func:`publish_rights` plus subscribing
    anywhere in the run. Egress to every identity: this process's own rights
    (everything in the run for a router, which relays) plus its subscriptions.
    """
    run = cfg.run_id
    space = keys.run_space(run)
    identities = [*ROLES, *cfg.robots]
    rules: list[dict[str, object]] = [
        {"id": f"{flow}-subscribe", "messages": list(_SUBSCRIBE), "flows": [flow], "permission": "allow", "key_exprs": [space]}
        for flow in ("ingress", "egress")
    ]
    subjects = [{"id": f"cn-{n}", "cert_common_names": [n]} for n in identities]
    policies: list[dict[str, object]] = [{"id": "subscribe", "rules": ["ingress-subscribe", "egress-subscribe"], "subjects": [f"cn-{n}" for n in identities]}]
    for n in identities:
        ingress = _rules_for(n, run, "ingress")
        if ingress:
            rules += ingress
            policies.append({"id": f"from-{n}", "rules": [r["id"] for r in ingress], "subjects": [f"cn-{n}"]})
    egress = _rules_for(cfg.name, run, "egress")
    if egress:
        rules += egress
        policies.append({"id": f"as-{cfg.name}", "rules": [r["id"] for r in egress], "subjects": [f"cn-{n}" for n in identities]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def tls_settings(cfg: SecureConfig) -> dict[str, object]:
    """``transport/link/tls``: mutual TLS with this identity's certificate on both listen and connect sides."""
    d = Path(cfg.cert_dir).absolute()  # the session may resolve paths from elsewhere
    cert, key = str(cert_path(d, cfg.name)), str(key_path(d, cfg.name))
    return {
        "root_ca_certificate": str(ca_path(d)),
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        "enable_mtls": True,
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
    }


def settings(cfg: SecureConfig) -> dict[str, object]:
    """Zenoh config ``path: value`` pairs that make a session secure (apply on top of the rest)."""
    cfg.check()
    return {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": tls_settings(cfg),
        "access_control": access_control(cfg),
    }
