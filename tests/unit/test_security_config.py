"""The secure-swarm config builder (transport.security) and ``swarm certs`` (no processes, no sessions)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm.app import cli
from swarm.app.certs import CertError, generate, parse_ids
from swarm.domain.errors import SwarmError, TransportError
from transport import keys
from transport.security import ROLES, SecureConfig, SecurityError, access_control, robot_identities, settings
from transport.zenoh_bus import ZenohOptions

RUN = "run1"
TEAM = ("r1", "r2", "r3")


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    generate(d, list(TEAM))
    return d


def allowed(acl: dict, subject_cn: str, flow: str, message: str, key: str) -> bool:
    """Whether ``acl`` lets ``message`` on ``key`` through in ``flow`` for a peer with that CN.

    Mirrors Zenoh's evaluation for this default-deny, allow-only table: some
    policy names a subject with that CN and a rule of that flow and message
    whose key expressions include the key.
    """
    assert acl["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in acl["rules"])
    subjects = {s["id"] for s in acl["subjects"] if subject_cn in s["cert_common_names"]}
    rules = {r["id"]: r for r in acl["rules"]}
    for policy in acl["policies"]:
        if not subjects & set(policy["subjects"]):
            continue
        for rule in (rules[rid] for rid in policy["rules"]):
            if flow in rule["flows"] and message in rule["messages"]:
                if any(zenoh.KeyExpr(e).includes(zenoh.KeyExpr(key)) for e in rule["key_exprs"]):
                    return True
    return False


def acl_for(certs: Path, name: str) -> dict:
    return access_control(SecureConfig.load(certs, name, RUN))


# --- the access-control table --------------------------------------------------------


@pytest.mark.parametrize("receiver", ["coordinator", "recorder", "launcher", "r2"])
def test_a_robot_may_put_only_its_own_keys(certs: Path, receiver: str) -> None:
    acl = acl_for(certs, receiver)
    own = [keys.robot_state(RUN, "r1"), f"swarm/{RUN}/robot/r1/extra", keys.event(RUN, "r1")]
    assert all(allowed(acl, "r1", "ingress", "put", k) for k in own)
    assert allowed(acl, "r1", "ingress", "liveliness_token", keys.alive(RUN, "robot", "r1"))
    others = [
        keys.robot_state(RUN, "r2"),
        keys.event(RUN, "r2"),
        keys.event(RUN, "coordinator"),
        keys.targets(RUN),
        f"swarm/{RUN}/robot/r10/state",  # a prefix of another id is not r1's
        keys.robot_state("other-run", "r1"),
        "swarm/**",
    ]
    assert not [k for k in others if allowed(acl, "r1", "ingress", "put", k)]
    assert not allowed(acl, "r1", "ingress", "liveliness_token", keys.alive(RUN, "robot", "r2"))
    assert not allowed(acl, "r1", "ingress", "liveliness_token", keys.alive(RUN, "coordinator"))


def test_only_the_coordinator_publishes_targets(certs: Path) -> None:
    acl = acl_for(certs, "r1")
    senders = [n for n in (*ROLES, *TEAM) if allowed(acl, n, "ingress", "put", keys.targets(RUN))]
    # The router relays (and filters its own clients by the same table); replay is the operator's tool.
    assert sorted(senders) == ["coordinator", "replay", "router"]
    assert allowed(acl, "coordinator", "ingress", "liveliness_token", keys.alive(RUN, "coordinator"))


def test_everyone_may_subscribe_to_the_run_and_nothing_else(certs: Path) -> None:
    acl = acl_for(certs, "coordinator")
    for n in (*ROLES, *TEAM):
        assert allowed(acl, n, "ingress", "declare_subscriber", keys.run_space(RUN))
        assert allowed(acl, n, "ingress", "declare_liveliness_subscriber", keys.alive_all(RUN))
        assert not allowed(acl, n, "ingress", "declare_subscriber", "swarm/**")
    assert not allowed(acl, "intruder", "ingress", "declare_subscriber", keys.run_space(RUN))
    assert not allowed(acl, "intruder", "ingress", "put", keys.robot_state(RUN, "r1"))


def test_egress_is_the_process_own_rights(certs: Path) -> None:
    acl = acl_for(certs, "r1")
    assert allowed(acl, "coordinator", "egress", "put", keys.robot_state(RUN, "r1"))
    assert not allowed(acl, "coordinator", "egress", "put", keys.robot_state(RUN, "r2"))
    assert not allowed(acl, "coordinator", "egress", "put", keys.targets(RUN))
    router = acl_for(certs, "router")
    assert allowed(router, "r2", "egress", "put", keys.robot_state(RUN, "r1"))  # it relays r1's state to r2


def test_settings_are_mutual_tls_only(certs: Path) -> None:
    cfg = SecureConfig.load(certs, "r2", RUN)
    s = settings(cfg)
    assert s["transport/link/protocols"] == ["tls"]
    tls = s["transport/link/tls"]
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert tls["root_ca_certificate"] == str(certs / "ca.pem")
    assert tls["connect_certificate"] == tls["listen_certificate"] == str(certs / "r2.pem")
    assert tls["connect_private_key"] == tls["listen_private_key"] == str(certs / "r2.key")
    assert s["access_control"]["enabled"] is True
    assert cfg.robots == TEAM == robot_identities(certs)


def test_zenoh_accepts_the_config_and_refuses_plain_endpoints(certs: Path) -> None:
    cfg = SecureConfig.load(certs, "recorder", RUN)
    conf = ZenohOptions(listen=["tls/127.0.0.1:0"], connect=["tls/localhost:7447"], secure=cfg).to_config()
    assert '"deny"' in conf.get_json("access_control/default_permission")
    assert "r1" in conf.get_json("access_control/subjects")
    with pytest.raises(TransportError, match="tcp/127.0.0.1:0"):
        ZenohOptions(listen=["tcp/127.0.0.1:0"], secure=cfg).to_config()


def test_load_names_what_is_missing(certs: Path, tmp_path: Path) -> None:
    with pytest.raises(SecurityError, match="no such directory"):
        SecureConfig.load(tmp_path / "nope", "r1", RUN)
    with pytest.raises(SecurityError, match="missing r9.pem"):
        SecureConfig.load(certs, "r9", RUN)
    with pytest.raises(SecurityError, match="run id"):
        SecureConfig.load(certs, "r1", "a/b")
    with pytest.raises(SecurityError, match="'coordinator'"):
        SecureConfig(certs, "r1", RUN, robots=("r1", "coordinator")).check()


# --- swarm certs ----------------------------------------------------------------------


def _load(d: Path, name: str) -> x509.Certificate:
    return x509.load_pem_x509_certificate((d / f"{name}.pem").read_bytes())


def test_certificates_load_have_the_right_cn_and_are_signed_by_the_ca(certs: Path) -> None:
    ca = _load(certs, "ca")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for name in (*ROLES, *TEAM):
        cert = _load(certs, name)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)  # raises if the signature is not the CA's
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert san.get_values_for_type(x509.DNSName) == ["localhost"]
        assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(eku)
        key = serialization.load_pem_private_key((certs / f"{name}.key").read_bytes(), password=None)
        assert key.public_key() == cert.public_key()
        assert stat.S_IMODE((certs / f"{name}.key").stat().st_mode) == 0o600


def test_a_second_run_reuses_the_ca_and_adds_robots(tmp_path: Path) -> None:
    first = generate(tmp_path, ["r1"])
    before = (tmp_path / "r1.pem").read_bytes()
    second = generate(tmp_path, ["r1", "r2"], hosts=["robot2.lan", "10.0.0.2"])
    assert first.ca_created and not second.ca_created
    assert list(second.certificates) == ["r2"] and "r1" in second.kept
    assert (tmp_path / "r1.pem").read_bytes() == before
    _load(tmp_path, "r2").verify_directly_issued_by(_load(tmp_path, "ca"))
    san = _load(tmp_path, "r2").extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "robot2.lan" in san.get_values_for_type(x509.DNSName)
    assert generate(tmp_path, ["r1"], force=True).certificates.keys() == {*ROLES, "r1"}
    assert (tmp_path / "r1.pem").read_bytes() != before


@pytest.mark.parametrize(
    ("ids", "message"),
    [("r1,r/2", "'r/2' must be"), ("r1,coordinator", "'coordinator' is reserved"), ("r1,r1", "repeated: r1"), (",", "no robot ids"), ("ca", "reserved")],
)
def test_bad_robot_ids_are_rejected(tmp_path: Path, ids: str, message: str) -> None:
    with pytest.raises(CertError, match=message):
        parse_ids(ids)
    assert issubclass(CertError, SwarmError)


def test_an_unwritable_directory_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(CertError, match="cannot create"):
        generate(blocker / "certs", ["r1"])
    assert cli.main(["certs", str(blocker / "certs"), "--robots", "r1"]) == 2
    assert "swarm certs: error: cannot create" in capsys.readouterr().err


def test_cli_writes_the_documented_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "c"
    assert cli.main(["certs", str(d), "--robots", "r1,r2"]) == 0
    names = sorted(p.name for p in d.iterdir())
    expected = ["ca.key", "ca.pem"] + sorted(f"{n}.{ext}" for n in (*ROLES, "r1", "r2") for ext in ("pem", "key"))
    assert names == sorted(expected)
    assert "CN r2" in capsys.readouterr().out


def test_run_refuses_a_team_without_certificates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "c"
    generate(d, ["r1", "r2"])  # convex has r1..r4
    assert cli.main(["run", "convex", "--secure", str(d), "--out", str(tmp_path / "D"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no certificate for robot r3, r4" in err and "swarm certs" in err
    assert not (tmp_path / "D").exists()


def test_subcommands_name_a_bad_secure_setup(certs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["robot", "convex", "--id", "r1", "--secure", str(certs), "--connect", "tcp/127.0.0.1:7447"]) == 2
    assert "every endpoint must be tls/HOST:PORT, got tcp/127.0.0.1:7447" in capsys.readouterr().err
    assert cli.main(["robot", "convex", "--id", "r4", "--secure", str(certs)]) == 2  # this directory has r1..r3
    assert "missing r4.pem" in capsys.readouterr().err
    assert cli.main(["replay", str(tmp_path / "x.mcap"), "--publish", "--secure", str(certs)]) == 2
    assert "give --run-id" in capsys.readouterr().err


def test_private_keys_are_owner_only_even_when_reissued(tmp_path: Path) -> None:
    generate(tmp_path, ["r1"])
    for key in tmp_path.glob("*.key"):
        key.chmod(0o644)  # as a copy or an old version may have left them
    old = os.umask(0)
    try:
        generate(tmp_path, ["r1"], force=True)
    finally:
        os.umask(old)
    keys = sorted(tmp_path.glob("*.key"))
    assert keys and all(k.stat().st_mode & 0o777 == 0o600 for k in keys), [(k.name, oct(k.stat().st_mode)) for k in keys]
    assert all(p.stat().st_mode & 0o777 == 0o644 for p in tmp_path.glob("*.pem"))
