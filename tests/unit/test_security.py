"""ground/security.py: the certificates (chain, names, usages, validity from the injected
clock), the files (modes, no overwrite), the access-control document and the Zenoh configs
(zenoh accepts them), and the errors of ``ground-station certs`` / ``acl``."""

from __future__ import annotations

import ipaddress
import json
import stat
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from cryptography.x509.verification import PolicyBuilder, Store, VerificationError

from uavcov.common.errors import InputError
from uavcov.common.keys import KeySpace
from uavcov.common.zenoh_bus import ZenohSettings, zenoh_config
from uavcov.ground.cli import main
from uavcov.ground.security import (
    CLOCK_SKEW,
    CertPlan,
    access_control,
    issue_uav,
    make_ca,
    parse_uav_ids,
    plan_certs,
    run_acl,
    run_certs,
    write_certs,
)

NOW = datetime(2025, 6, 1, 12, 0, tzinfo=UTC)


def cn(cert: x509.Certificate) -> str:
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def ext(cert: x509.Certificate, cls: type[Any]) -> Any:
    return cert.extensions.get_extension_for_class(cls).value


@pytest.fixture(scope="module")
def plan() -> CertPlan:
    return plan_certs((1, 2), NOW, days=30, ca_days=400, hosts=("gs.local", "localhost"),
                      ips=("127.0.0.1", "192.168.1.10"))


# ---- certificates -------------------------------------------------------------------------------


def test_the_ca_is_a_self_signed_p256_authority_valid_from_the_injected_clock(
        plan: CertPlan) -> None:
    ca = plan.ca.certificate
    assert plan.new_ca
    assert cn(ca) == "uavcov operator CA"
    assert ca.issuer == ca.subject
    ca.verify_directly_issued_by(ca)
    assert isinstance(plan.ca.key, ec.EllipticCurvePrivateKey)
    assert plan.ca.key.curve.name == "secp256r1"
    basic = ext(ca, x509.BasicConstraints)
    assert basic.ca
    assert basic.path_length == 0
    usage = ext(ca, x509.KeyUsage)
    assert usage.key_cert_sign
    assert usage.crl_sign
    assert not usage.digital_signature
    assert ca.not_valid_before_utc == NOW - CLOCK_SKEW
    assert ca.not_valid_after_utc == NOW + timedelta(days=400)


def test_the_ground_and_uav_certificates_chain_to_the_ca_with_their_names_and_usages(
        plan: CertPlan) -> None:
    ca = plan.ca.certificate
    ground, uav1, uav2 = plan.leaves
    assert [leaf.name for leaf in plan.leaves] == ["ground", "uav1", "uav2"]
    assert [cn(leaf.certificate) for leaf in plan.leaves] == ["ground", "uav1", "uav2"]
    for leaf in plan.leaves:
        cert = leaf.certificate
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)
        assert leaf.key.curve.name == "secp256r1"
        assert not ext(cert, x509.BasicConstraints).ca
        usage = ext(cert, x509.KeyUsage)
        assert usage.digital_signature
        assert not usage.key_cert_sign
        assert cert.not_valid_before_utc == NOW - CLOCK_SKEW
        assert cert.not_valid_after_utc == NOW + timedelta(days=30)
        assert ext(cert, x509.AuthorityKeyIdentifier).key_identifier == ext(
            ca, x509.SubjectKeyIdentifier).digest
    san = ext(ground.certificate, x509.SubjectAlternativeName)
    assert san.get_values_for_type(x509.DNSName) == ["gs.local", "localhost"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1"),
                                                      ipaddress.ip_address("192.168.1.10")]
    assert list(ext(ground.certificate, x509.ExtendedKeyUsage)) == [
        ExtendedKeyUsageOID.SERVER_AUTH]
    for leaf in (uav1, uav2):
        assert list(ext(leaf.certificate, x509.ExtendedKeyUsage)) == [
            ExtendedKeyUsageOID.CLIENT_AUTH]
        assert ext(leaf.certificate, x509.SubjectAlternativeName).get_values_for_type(
            x509.DNSName) == [leaf.name]


def test_a_webpki_style_verifier_accepts_the_chain_within_the_validity_only(
        plan: CertPlan) -> None:
    store = Store([plan.ca.certificate])
    ground, uav1, _ = plan.leaves
    at = NOW + timedelta(days=1)
    for name in (x509.DNSName("gs.local"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))):
        PolicyBuilder().store(store).time(at).build_server_verifier(name).verify(
            ground.certificate, [])
    client = PolicyBuilder().store(store).time(at).build_client_verifier().verify(
        uav1.certificate, [])
    assert client.chain[-1] == plan.ca.certificate
    with pytest.raises(VerificationError):  # not a name of the ground
        PolicyBuilder().store(store).time(at).build_server_verifier(
            x509.DNSName("evil.example")).verify(ground.certificate, [])
    with pytest.raises(VerificationError, match=r"(?i)expired|validity|not valid"):
        PolicyBuilder().store(store).time(NOW + timedelta(days=31)).build_client_verifier(
        ).verify(uav1.certificate, [])


def test_a_certificate_never_outlives_its_ca() -> None:
    ca = make_ca(NOW, days=10)
    assert issue_uav(ca, 3, NOW, days=365).certificate.not_valid_after_utc == (
        ca.certificate.not_valid_after_utc)


def test_uav_ids_flags_and_days_are_checked_naming_the_flag() -> None:
    assert parse_uav_ids("3,1, 2") == (1, 2, 3)
    for text in ("", "0", "01", "a", "1,1", "-1", "1;2"):
        with pytest.raises(InputError) as err:
            parse_uav_ids(text)
        assert err.value.field == "--uavs", text
    for kwargs, flag in (({"hosts": ("bad host",)}, "--ground-host"),
                         ({"ips": ("300.1.1.1",)}, "--ground-ip"),
                         ({"hosts": (), "ips": ()}, "--ground-host"),
                         ({"days": 0}, "--days"), ({"ca_days": 0}, "--ca-days")):
        with pytest.raises(InputError) as err:
            plan_certs((1,), NOW, **kwargs)
        assert err.value.field == flag, kwargs


# ---- files --------------------------------------------------------------------------------------


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_keys_are_written_0600_and_nothing_is_overwritten_without_force(
        tmp_path: Path) -> None:
    out = tmp_path / "tls"
    plan, written = run_certs(out, "1,2", now=NOW)
    assert sorted(p.name for p in written) == sorted(
        f"{stem}{suffix}" for stem in ("ca", "ground", "uav1", "uav2")
        for suffix in (".pem", "-key.pem"))
    assert mode(out) == 0o700
    for path in written:
        assert mode(path) == (0o600 if path.name.endswith("-key.pem") else 0o644), path
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    with pytest.raises(InputError) as err:
        run_certs(out, "1,2", now=NOW)
    assert err.value.field == "--force"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before

    # Rotating UAV 2: the existing CA signs its new certificate; nothing else changes.
    plan2, written2 = run_certs(out, "2", ground=False, force=True, now=NOW)
    assert not plan2.new_ca
    assert [p.name for p in written2] == ["uav2-key.pem", "uav2.pem"]
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {n for n in after if after[n] != before[n]} == {"uav2.pem", "uav2-key.pem"}
    new_uav2 = x509.load_pem_x509_certificate(after["uav2.pem"])
    new_uav2.verify_directly_issued_by(plan.ca.certificate)
    assert mode(out / "uav2-key.pem") == 0o600


def test_a_ca_is_never_overwritten_and_must_be_whole(tmp_path: Path) -> None:
    out = tmp_path / "tls"
    out.mkdir()
    (out / "ca.pem").write_text("x")
    with pytest.raises(InputError, match=r"ca-key\.pem"):
        run_certs(out, "1", now=NOW)
    with pytest.raises(InputError, match="never overwritten"):
        write_certs(out, plan_certs((1,), NOW), force=True)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError) as err:
        run_certs(tmp_path / "file", "1", now=NOW)
    assert err.value.field == "--out"


# ---- access control and configs ----------------------------------------------------------------


def expected_rules(n: int) -> list[dict[str, Any]]:
    ns = "uavcov"

    def rule(name: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
        return {"id": f"uav{n}-{name}", "permission": "allow", "flows": [flow],
                "messages": messages, "key_exprs": keys}

    return [
        rule("publish", "ingress", ["put", "delete"],
             [f"{ns}/uav/{n}/tour", f"{ns}/uav/{n}/telemetry", f"{ns}/uav/{n}/progress",
              f"{ns}/uav/{n}/capture", f"{ns}/uav/{n}/track",
              f"{ns}/uav/{n}/sortie", f"{ns}/uav/{n}/ack"]),
        rule("alive", "ingress", ["liveliness_token"], [f"{ns}/alive/uav/{n}"]),
        rule("subscribe", "ingress", ["declare_subscriber"],
             [f"{ns}/uav/{n}/assignment", f"{ns}/uav/{n}/command"]),
        rule("receive", "egress", ["put"],
             [f"{ns}/uav/{n}/assignment", f"{ns}/uav/{n}/command"]),
        rule("query", "ingress", ["query"], [f"{ns}/uav/{n}/assignment"]),
        rule("reply", "egress", ["reply"], [f"{ns}/uav/{n}/assignment"]),
    ]


def test_the_access_control_document_for_two_uavs_is_exactly_this() -> None:
    ids = ["publish", "alive", "subscribe", "receive", "query", "reply"]
    assert access_control(KeySpace(), (1, 2), "mtls") == {
        "enabled": True,
        "default_permission": "deny",
        "rules": expected_rules(1) + expected_rules(2),
        "subjects": [{"id": "uav1", "cert_common_names": ["uav1"]},
                     {"id": "uav2", "cert_common_names": ["uav2"]}],
        "policies": [{"rules": [f"uav1-{i}" for i in ids], "subjects": ["uav1"]},
                     {"rules": [f"uav2-{i}" for i in ids], "subjects": ["uav2"]}],
    }
    usrpwd = access_control(KeySpace("fleet/a"), (7,), "usrpwd")
    assert usrpwd["subjects"] == [{"id": "uav7", "usernames": ["uav7"]}]
    assert usrpwd["rules"][0]["key_exprs"][0] == "fleet/a/uav/7/tour"


def zget(path: Path, key: str) -> Any:
    """``key`` of the config file as zenoh parsed it (the way start/uav-agent load it)."""
    return json.loads(zenoh_config(ZenohSettings(config_file=path)).get_json(key))


def test_acl_writes_mtls_configs_that_zenoh_accepts(tmp_path: Path) -> None:
    tls = tmp_path / "tls"
    run_certs(tls, "1,2", now=NOW)
    out = tmp_path / "cfg"
    written = run_acl(out, "1,2", tls_dir=tls, listen="tls/127.0.0.1:7500")
    assert [p.name for p in written] == ["ground.json5", "uav1.json5", "uav2.json5"]
    ground = out / "ground.json5"
    assert zget(ground, "mode") == "router"
    assert zget(ground, "listen/endpoints") == ["tls/127.0.0.1:7500"]
    assert zget(ground, "transport/link/tls/enable_mtls") is True
    assert zget(ground, "transport/link/tls/root_ca_certificate") == str(tls / "ca.pem")
    assert zget(ground, "transport/link/tls/listen_certificate") == str(tls / "ground.pem")
    assert zget(ground, "access_control/default_permission") == "deny"
    assert zget(ground, "access_control/rules") == expected_rules(1) + expected_rules(2)
    assert zget(ground, "scouting/multicast/enabled") is False
    uav1 = out / "uav1.json5"
    assert zget(uav1, "mode") == "client"
    assert zget(uav1, "connect/endpoints") == ["tls/localhost:7500"]  # the cert's first name
    assert zget(uav1, "transport/link/tls/enable_mtls") is True  # or it never sends its cert
    assert zget(uav1, "transport/link/tls/connect_certificate") == str(tls / "uav1.pem")
    assert zget(uav1, "transport/link/tls/connect_private_key") == str(tls / "uav1-key.pem")
    assert json.loads(uav1.read_text())["transport"]["link"]["tls"]["root_ca_certificate"] == (
        str(tls / "ca.pem"))
    with pytest.raises(InputError) as err:
        run_acl(out, "1,2", tls_dir=tls)
    assert err.value.field == "--force"
    run_acl(out, "1", tls_dir=tls, force=True, agent_tls_dir=Path("/etc/uavcov"),
            connect="tls/127.0.0.1:7447")
    doc = json.loads(uav1.read_text())
    assert doc["transport"]["link"]["tls"]["connect_certificate"] == "/etc/uavcov/uav1.pem"
    assert doc["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]


def test_acl_with_users_writes_usrpwd_over_tls(tmp_path: Path) -> None:
    tls = tmp_path / "tls"
    run_certs(tls, "1,2", now=NOW)
    users = tmp_path / "users.txt"
    users.write_text("# fleet\n\nuav1:s3cret:with-colon\nuav2:two\nother:x\n")
    out = tmp_path / "cfg"
    run_acl(out, "1,2", tls_dir=tls, users=users)
    ground = out / "ground.json5"
    assert (out / "users.txt").read_text() == "uav1:s3cret:with-colon\nuav2:two\n"
    assert mode(out / "users.txt") == 0o600
    assert zget(ground, "transport/auth/usrpwd/dictionary_file") == str(
        (out / "users.txt").resolve())
    assert zget(ground, "transport/link/tls/listen_private_key") == str(tls / "ground-key.pem")
    assert zget(ground, "listen/endpoints") == ["tls/0.0.0.0:7447"]
    subject = zget(ground, "access_control/subjects")[0]
    assert {k: v for k, v in subject.items() if v is not None} == {"id": "uav1",
                                                                   "usernames": ["uav1"]}
    uav1 = out / "uav1.json5"
    assert mode(uav1) == 0o600  # a password inside
    doc = json.loads(uav1.read_text())
    assert doc["transport"]["auth"] == {"usrpwd": {"user": "uav1",
                                                   "password": "s3cret:with-colon"}}
    assert doc["transport"]["link"]["tls"] == {"root_ca_certificate": str(tls / "ca.pem")}
    assert zget(uav1, "mode") == "client"


def test_acl_errors_name_the_flag(tmp_path: Path) -> None:
    tls = tmp_path / "tls"
    run_certs(tls, "1", now=NOW)
    out = tmp_path / "cfg"
    users = tmp_path / "users.txt"
    users.write_text("uav1\n")
    cases: list[tuple[dict[str, Any], str]] = [
        ({"tls_dir": None}, "--tls-dir"),
        ({"tls_dir": None, "users": users}, "--tls-dir"),
        ({"tls_dir": tls, "uavs": "1,2"}, "--tls-dir"),  # no uav2.pem
        ({"tls_dir": tls, "listen": "tcp/0.0.0.0:7447"}, "--listen"),
        ({"tls_dir": tls, "connect": "tls/evil.example:7447"}, "--connect"),
        ({"tls_dir": tls, "namespace": "a/*"}, "--namespace"),
        ({"tls_dir": tls, "users": users}, "line 1"),
        ({"tls_dir": tls, "users": tmp_path / "none.txt"}, "--users"),
    ]
    for kwargs, field in cases:
        args: dict[str, Any] = {"uavs": "1", **kwargs}
        uavs = args.pop("uavs")
        with pytest.raises(InputError) as err:
            run_acl(out, uavs, **args)
        assert err.value.field == field, kwargs
    users.write_text("uav2:x\n")
    with pytest.raises(InputError, match="no password for uav1"):
        run_acl(out, "1", tls_dir=tls, users=users)
    assert not out.exists()


def test_the_cli_runs_certs_and_acl_and_reports_bad_input(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tls, cfg = tmp_path / "tls", tmp_path / "cfg"
    assert main(["certs", "--out", str(tls), "--uavs", "1,2", "--ground-host", "gs.local",
                 "--ground-ip", "10.0.0.1", "--days", "10"]) == 0
    assert "wrote" in capsys.readouterr().out
    ground = x509.load_pem_x509_certificate((tls / "ground.pem").read_bytes())
    assert ext(ground, x509.SubjectAlternativeName).get_values_for_type(x509.DNSName) == [
        "gs.local"]
    assert main(["certs", "--out", str(tls), "--uavs", "3", "--no-ground"]) == 0
    assert "using the existing CA" in capsys.readouterr().out
    assert main(["acl", "--uavs", "1,2,3", "--tls-dir", str(tls), "--out", str(cfg)]) == 0
    assert json.loads((cfg / "uav3.json5").read_text())["connect"]["endpoints"] == [
        "tls/gs.local:7447"]
    assert main(["certs", "--out", str(tls), "--uavs", "1,x"]) == 2
    assert "--uavs: 'x' is not a UAV id" in capsys.readouterr().err


def test_an_agent_may_put_its_own_track_and_not_another_uavs() -> None:
    from uavcov.common.bus import key_matches

    keys = KeySpace()
    acl = access_control(keys, (1, 2), "usrpwd")
    by_id = {r["id"]: r for r in acl["rules"]}
    (policy,) = [p for p in acl["policies"] if p["subjects"] == ["uav1"]]
    puts = [e for rid in policy["rules"] for e in by_id[rid]["key_exprs"]
            if by_id[rid]["flows"] == ["ingress"] and "put" in by_id[rid]["messages"]]
    assert any(key_matches(e, keys.track(1)) for e in puts)
    assert not any(key_matches(e, keys.track(2)) for e in puts)
    assert all("*" not in e for e in puts)  # its own keys, spelled out

