"""Certificates and Zenoh security configs for a uavcov fleet (see docs/security.md).

* ``ground-station certs``: an operator CA (``ca.pem``, ``ca-key.pem``), the ground
  router's server certificate (``ground.pem``, CN ``ground``, SAN from the flags) and one
  client certificate per UAV (``uav<N>.pem``, CN ``uav<N>``), all EC P-256. The pure
  functions (:func:`make_ca`, :func:`issue_ground`, :func:`issue_uav`,
  :func:`plan_certs`) take the clock as an argument; :func:`write_certs` writes the files
  (keys mode 0600, never over an existing file unless ``force``, never over a CA).
* ``ground-station acl``: ready-to-use Zenoh JSON5 configs, ``ground.json5`` (router: TLS
  listen with mutual TLS, or user/password over TLS, plus ``access_control``) and one
  ``uav<N>.json5`` per agent (client mode). The rules are built from
  :class:`~uavcov.common.keys.KeySpace` (:func:`access_control`), so that key names never
  drift from what the ground and the agents use; every transport not named is denied.

The Zenoh settings follow what was verified on zenoh 1.10.2 (../shared/zenoh-notes.md §5):
the agent needs ``enable_mtls: true`` as well as its certificate, user/password goes over
TLS only, agents are clients, subjects are certificate common names or user names (never
zids), and the ground router's own in-process session needs no subject.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import secrets
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, Literal

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from uavcov.common.errors import InputError
from uavcov.common.keys import KeySpace

__all__ = [
    "CA_COMMON_NAME",
    "CLOCK_SKEW",
    "GROUND_COMMON_NAME",
    "Auth",
    "CertPlan",
    "Issued",
    "access_control",
    "agent_config",
    "ground_config",
    "issue_ground",
    "issue_uav",
    "load_ca",
    "make_ca",
    "parse_uav_ids",
    "plan_certs",
    "read_users",
    "run_acl",
    "run_certs",
    "uav_name",
    "write_certs",
]

CA_COMMON_NAME = "uavcov operator CA"
GROUND_COMMON_NAME = "ground"
ORGANIZATION = "uavcov"
#: Certificates are valid from this long before "now": a UAV's clock a little behind the
#: ground's must not make a fresh certificate "not yet valid".
CLOCK_SKEW = timedelta(hours=1)
DEFAULT_DAYS = 365
DEFAULT_CA_DAYS = 3650
DEFAULT_LISTEN = "tls/0.0.0.0:7447"

Auth = Literal["mtls", "usrpwd"]

_DNS = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)"
                  r"(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")
_TLS_ENDPOINT = re.compile(r"^tls/(?P<host>\[[0-9A-Fa-f:.]+\]|[^:/\[\]]+):(?P<port>\d{1,5})$")
_USER = re.compile(r"^[A-Za-z0-9_.\-]+$")


def uav_name(uav_id: int) -> str:
    """``uav<N>``: the certificate common name, user name, ACL subject and file stem."""
    return f"uav{uav_id}"


def parse_uav_ids(text: str, flag: str = "--uavs") -> tuple[int, ...]:
    """``"1,2,3"`` -> ``(1, 2, 3)``, sorted; InputError naming ``flag`` for anything but
    distinct canonical integers >= 1 (``01`` would alias UAV 1's keys)."""
    ids: list[int] = []
    for part in text.split(","):
        item = part.strip()
        if not (item.isascii() and item.isdigit()) or item.startswith("0"):
            raise InputError("command line", flag, f"{item!r} is not a UAV id (an integer "
                             ">= 1 without leading zeros; give a list such as 1,2,3)")
        if int(item) in ids:
            raise InputError("command line", flag, f"UAV id {item} is given twice")
        ids.append(int(item))
    return tuple(sorted(ids))


# ---- certificates -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Issued:
    """A certificate and its private key; ``name`` is the file stem (``ca``, ``ground``,
    ``uav<N>``): ``<name>.pem`` and ``<name>-key.pem``."""

    name: str
    certificate: x509.Certificate
    key: ec.EllipticCurvePrivateKey

    def cert_pem(self) -> bytes:
        return self.certificate.public_bytes(serialization.Encoding.PEM)

    def key_pem(self) -> bytes:
        # Unencrypted PKCS#8: Zenoh reads the key without a passphrase (hence mode 0600).
        return self.key.private_bytes(serialization.Encoding.PEM,
                                      serialization.PrivateFormat.PKCS8,
                                      serialization.NoEncryption())


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, ORGANIZATION),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _validity(now: datetime, days: int, flag: str) -> tuple[datetime, datetime]:
    if days < 1:
        raise InputError("command line", flag, f"{days} must be >= 1 (days)")
    if now.tzinfo is None:
        raise ValueError("now must be timezone-aware")
    return now - CLOCK_SKEW, now + timedelta(days=days)


def make_ca(now: datetime, days: int = DEFAULT_CA_DAYS) -> Issued:
    """A new operator CA: self-signed, CN :data:`CA_COMMON_NAME`, may sign end-entity
    certificates only (path length 0), valid from ``now - CLOCK_SKEW`` for ``days``."""
    key = ec.generate_private_key(ec.SECP256R1())
    not_before, not_after = _validity(now, days, "--ca-days")
    name = _name(CA_COMMON_NAME)
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (x509.CertificateBuilder()
            .subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(not_before).not_valid_after(not_after)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(
                digital_signature=False, content_commitment=False, key_encipherment=False,
                data_encipherment=False, key_agreement=False, key_cert_sign=True,
                crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(ski, critical=False)
            .sign(key, hashes.SHA256()))
    return Issued("ca", cert, key)


def _issue(ca: Issued, name: str, common_name: str, now: datetime, days: int,
           usage: x509.ObjectIdentifier, san: Sequence[x509.GeneralName]) -> Issued:
    key = ec.generate_private_key(ec.SECP256R1())
    not_before, not_after = _validity(now, days, "--days")
    # Never past the CA: a chain is only as valid as its issuer.
    not_after = min(not_after, ca.certificate.not_valid_after_utc)
    builder = (x509.CertificateBuilder()
               .subject_name(_name(common_name)).issuer_name(ca.certificate.subject)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(not_before).not_valid_after(not_after)
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(
                   digital_signature=True, content_commitment=False, key_encipherment=False,
                   data_encipherment=False, key_agreement=False, key_cert_sign=False,
                   crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                              critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                   ca.key.public_key()), critical=False))
    if san:
        builder = builder.add_extension(x509.SubjectAlternativeName(list(san)), critical=False)
    return Issued(name, builder.sign(ca.key, hashes.SHA256()), key)


def _parse_hosts(hosts: Iterable[str]) -> list[str]:
    out = []
    for host in hosts:
        if not _DNS.match(host):
            raise InputError("command line", "--ground-host",
                             f"{host!r} is not a DNS name such as gs.local or localhost")
        out.append(host.lower())
    return out


def _parse_ips(ips: Iterable[str]) -> list[ipaddress.IPv4Address | ipaddress.IPv6Address]:
    out = []
    for text in ips:
        try:
            out.append(ipaddress.ip_address(text))
        except ValueError:
            raise InputError("command line", "--ground-ip",
                             f"{text!r} is not an IP address such as 192.168.1.10") from None
    return out


def issue_ground(ca: Issued, now: datetime, days: int = DEFAULT_DAYS,
                 hosts: Sequence[str] = ("localhost",),
                 ips: Sequence[str] = ("127.0.0.1",)) -> Issued:
    """The ground router's TLS server certificate: CN ``ground``, extended key usage
    serverAuth, subjectAltName the DNS names ``hosts`` and the addresses ``ips`` (the names
    agents put in their ``connect`` endpoint)."""
    dns, addrs = _parse_hosts(hosts), _parse_ips(ips)
    if not dns and not addrs:
        raise InputError("command line", "--ground-host",
                         "the ground certificate needs at least one name or IP address")
    san: list[x509.GeneralName] = [x509.DNSName(h) for h in dns]
    san += [x509.IPAddress(a) for a in addrs]
    return _issue(ca, "ground", GROUND_COMMON_NAME, now, days,
                  ExtendedKeyUsageOID.SERVER_AUTH, san)


def issue_uav(ca: Issued, uav_id: int, now: datetime, days: int = DEFAULT_DAYS) -> Issued:
    """UAV ``uav_id``'s TLS client certificate: CN ``uav<N>`` (the ACL subject), extended
    key usage clientAuth, subjectAltName DNS ``uav<N>`` (Zenoh does not need it; RFC 5280
    verifiers such as cryptography's want one)."""
    if uav_id < 1:
        raise InputError("command line", "--uavs", f"{uav_id} is not a UAV id (>= 1)")
    return _issue(ca, uav_name(uav_id), uav_name(uav_id), now, days,
                  ExtendedKeyUsageOID.CLIENT_AUTH, [x509.DNSName(uav_name(uav_id))])


@dataclass(frozen=True)
class CertPlan:
    """What ``certs`` writes: the CA (``new_ca``: False when an existing one is reused, and
    then not written) and the end-entity certificates."""

    ca: Issued
    new_ca: bool
    leaves: tuple[Issued, ...]


def plan_certs(uav_ids: Sequence[int], now: datetime, *, days: int = DEFAULT_DAYS,
               ca_days: int = DEFAULT_CA_DAYS, hosts: Sequence[str] = ("localhost",),
               ips: Sequence[str] = ("127.0.0.1",), ground: bool = True,
               ca: Issued | None = None) -> CertPlan:
    """Every certificate of a fleet, in order ground, uav<N>... (a new CA unless ``ca``)."""
    new_ca = ca is None
    authority = make_ca(now, ca_days) if ca is None else ca
    leaves = [issue_ground(authority, now, days, hosts, ips)] if ground else []
    leaves += [issue_uav(authority, uav, now, days) for uav in uav_ids]
    return CertPlan(authority, new_ca, tuple(leaves))


def load_ca(folder: Path) -> Issued | None:
    """The CA kept in ``folder`` (``ca.pem`` + ``ca-key.pem``), None when there is none;
    InputError when only one of them is there, or they do not belong together."""
    cert_path, key_path = folder / "ca.pem", folder / "ca-key.pem"
    if not cert_path.exists() and not key_path.exists():
        return None
    for path in (cert_path, key_path):
        if not path.is_file():
            raise InputError(str(path), "--out", "missing: the CA needs both ca.pem and "
                             "ca-key.pem (or neither, for a new CA)")
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(str(folder), "--out", f"cannot read the CA: {exc}") from None
    public = cert.public_key()
    if not isinstance(key, ec.EllipticCurvePrivateKey) or not isinstance(
            public, ec.EllipticCurvePublicKey) or (
            key.public_key().public_numbers() != public.public_numbers()):
        raise InputError(str(key_path), "--out", "is not the private key of ca.pem")
    return Issued("ca", cert, key)


def _write_file(path: Path, data: bytes, mode: int) -> None:
    """``data`` into ``path`` with ``mode``, atomically (a temporary file renamed over it)."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), mode)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)  # the umask cannot widen it, but be explicit
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _out_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(str(out), "--out", "is not a folder")
    try:
        out.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(out), "--out", f"cannot create the folder: {exc.strerror}") from None


def write_certs(out: Path, plan: CertPlan, *, force: bool = False) -> list[Path]:
    """Write ``plan`` into ``out`` (created mode 0700): keys mode 0600, certificates 0644.
    InputError before anything is written when a file exists (unless ``force``; an existing
    CA is never overwritten: a new CA invalidates every certificate it signed)."""
    files: list[tuple[Path, bytes, int]] = []
    issued = ([plan.ca] if plan.new_ca else []) + list(plan.leaves)
    for item in issued:
        files.append((out / f"{item.name}-key.pem", item.key_pem(), 0o600))
        files.append((out / f"{item.name}.pem", item.cert_pem(), 0o644))
    if out.exists():
        existing = [p for p, _, _ in files if p.exists() or p.is_symlink()]
        ca_files = [p for p in existing if p.name in ("ca.pem", "ca-key.pem")]
        if ca_files:
            raise InputError(str(ca_files[0]), "--out", "a CA is already there: it is never "
                             "overwritten (use another --out folder for a new CA)")
        if existing and not force:
            names = ", ".join(p.name for p in existing)
            raise InputError(str(out), "--force", f"would overwrite {names}: give --force to "
                             "replace them")
    _out_folder(out)
    written = []
    for path, data, mode in files:
        try:
            _write_file(path, data, mode)
        except OSError as exc:
            raise InputError(str(path), "--out", f"cannot write: {exc.strerror}") from None
        written.append(path)
    return written


def _split(values: Sequence[str]) -> list[str]:
    return [v.strip() for text in values for v in text.split(",") if v.strip()]


def run_certs(out: Path, uavs: str, *, hosts: Sequence[str] = (), ips: Sequence[str] = (),
              days: int = DEFAULT_DAYS, ca_days: int = DEFAULT_CA_DAYS, ground: bool = True,
              force: bool = False, now: datetime | None = None) -> tuple[CertPlan, list[Path]]:
    """``ground-station certs``: reuse the CA in ``out`` if there is one, else make one;
    issue the ground's and the UAVs' certificates; write them. ``hosts``/``ips``: the
    ground's names (repeatable flags, each may be a comma list), default localhost and
    127.0.0.1 when neither is given."""
    uav_ids = parse_uav_ids(uavs)
    host_list, ip_list = _split(hosts), _split(ips)
    if not host_list and not ip_list:
        host_list, ip_list = ["localhost"], ["127.0.0.1"]
    ca = load_ca(out) if out.is_dir() else None
    plan = plan_certs(uav_ids, now or datetime.now(UTC), days=days, ca_days=ca_days,
                      hosts=host_list, ips=ip_list, ground=ground, ca=ca)
    return plan, write_certs(out, plan, force=force)


# ---- access control and Zenoh configs ----------------------------------------------------------


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": key_exprs}


def uav_rules(keys: KeySpace, uav_id: int) -> list[dict[str, Any]]:
    """What agent ``uav_id`` may do through the ground's router, and nothing more:

    * put (and delete) its tour, telemetry, progress, captures, the track it flew out of
      reach, its sorties and its command acks; declare its liveliness token;
    * subscribe to its assignment and command keys, and be sent puts on them;
    * query its assignment key (a late joiner, and the final flush) and be sent the reply.
    """
    name = uav_name(uav_id)
    own_in = [keys.assignment(uav_id), keys.command(uav_id)]
    return [
        _rule(f"{name}-publish", "ingress", ["put", "delete"],
              [keys.tour(uav_id), keys.telemetry(uav_id), keys.progress(uav_id),
               keys.capture(uav_id), keys.track(uav_id), keys.sortie(uav_id),
               keys.ack(uav_id)]),
        _rule(f"{name}-alive", "ingress", ["liveliness_token"], [keys.alive_uav(uav_id)]),
        _rule(f"{name}-subscribe", "ingress", ["declare_subscriber"], own_in),
        _rule(f"{name}-receive", "egress", ["put"], own_in),
        _rule(f"{name}-query", "ingress", ["query"], [keys.assignment(uav_id)]),
        _rule(f"{name}-reply", "egress", ["reply"], [keys.assignment(uav_id)]),
    ]


def access_control(keys: KeySpace, uav_ids: Sequence[int], auth: Auth) -> dict[str, Any]:
    """The router's ``access_control`` block: default deny, per UAV :func:`uav_rules` for
    the subject whose certificate CN (``mtls``) or user name (``usrpwd``) is ``uav<N>``."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    field = "cert_common_names" if auth == "mtls" else "usernames"
    for uav in uav_ids:
        name = uav_name(uav)
        own = uav_rules(keys, uav)
        rules += own
        subjects.append({"id": name, field: [name]})
        policies.append({"rules": [r["id"] for r in own], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _no_scouting() -> dict[str, Any]:
    return {"multicast": {"enabled": False}}


def ground_config(keys: KeySpace, uav_ids: Sequence[int], auth: Auth, *, listen: str,
                  ca: str, cert: str, key: str, users_file: str | None = None) -> dict[str, Any]:
    """``ground.json5``: the router listening on ``listen`` (a ``tls/`` endpoint) with its
    certificate, mutual TLS (``mtls``: clients must show a certificate of ``ca``) or a
    user/password dictionary (``usrpwd``), and :func:`access_control`."""
    tls: dict[str, Any] = {"listen_certificate": cert, "listen_private_key": key}
    transport: dict[str, Any] = {"link": {"tls": tls}}
    if auth == "mtls":
        tls.update({"root_ca_certificate": ca, "enable_mtls": True})
    else:
        if users_file is None:
            raise ValueError("usrpwd needs a users file")
        transport["auth"] = {"usrpwd": {"dictionary_file": users_file}}
    return {"mode": "router", "listen": {"endpoints": [listen]}, "scouting": _no_scouting(),
            "transport": transport, "access_control": access_control(keys, uav_ids, auth)}


def agent_config(uav_id: int, auth: Auth, *, connect: str, ca: str, cert: str | None = None,
                 key: str | None = None, password: str | None = None) -> dict[str, Any]:
    """``uav<N>.json5``: a client of the ground's router at ``connect`` that trusts ``ca``
    and shows its certificate (``mtls``; the client needs ``enable_mtls`` too, or it never
    sends it) or its user name and password (``usrpwd``, over TLS)."""
    tls: dict[str, Any] = {"root_ca_certificate": ca}
    transport: dict[str, Any] = {"link": {"tls": tls}}
    if auth == "mtls":
        if cert is None or key is None:
            raise ValueError("mtls needs the agent's certificate and key")
        tls.update({"enable_mtls": True, "connect_certificate": cert,
                    "connect_private_key": key})
    else:
        if password is None:
            raise ValueError("usrpwd needs a password")
        transport["auth"] = {"usrpwd": {"user": uav_name(uav_id), "password": password}}
    return {"mode": "client", "connect": {"endpoints": [connect]},
            "scouting": _no_scouting(), "transport": transport}


def read_users(path: Path, uav_ids: Sequence[int]) -> dict[str, str]:
    """``user:password`` lines (blank lines and ``#`` comments skipped) -> the passwords of
    ``uav<N>`` for ``uav_ids``; InputError naming the file, the line or the missing user."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(str(path), "--users", f"cannot read: {exc.strerror}") from None
    users: dict[str, str] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not _USER.match(user) or not password:
            raise InputError(str(path), f"line {n}", "is not user:password (user: letters, "
                             "digits, '_', '.', '-'; a non-empty password)")
        if user in users:
            raise InputError(str(path), f"line {n}", f"user {user!r} is given twice")
        users[user] = password
    missing = [uav_name(u) for u in uav_ids if uav_name(u) not in users]
    if missing:
        raise InputError(str(path), "--users", f"no password for {', '.join(missing)}")
    return {uav_name(u): users[uav_name(u)] for u in uav_ids}


def _tls_endpoint(flag: str, endpoint: str) -> tuple[str, int]:
    m = _TLS_ENDPOINT.match(endpoint)
    if m is None or not 0 < int(m.group("port")) <= 65535:
        raise InputError("command line", flag, f"{endpoint!r} is not a TLS endpoint such as "
                         "tls/0.0.0.0:7447 (tls/<host>:<port>)")
    return m.group("host").strip("[]"), int(m.group("port"))


def _ground_names(cert: x509.Certificate) -> list[str]:
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return []
    names: list[str] = [str(n) for n in san.get_values_for_type(x509.DNSName)]
    names += [str(a) for a in san.get_values_for_type(x509.IPAddress)]
    return names


def _dump(doc: dict[str, Any]) -> bytes:
    # JSON is JSON5: written by the json module, read by zenoh.Config.from_file.
    return (json.dumps(doc, indent=2) + "\n").encode()


def run_acl(out: Path, uavs: str, *, tls_dir: Path | None, users: Path | None = None,
            namespace: str = "uavcov", listen: str = DEFAULT_LISTEN,
            connect: str | None = None, agent_tls_dir: Path | None = None,
            force: bool = False) -> list[Path]:
    """``ground-station acl``: write ``ground.json5`` and ``uav<N>.json5`` into ``out``
    (with ``users``, also ``users.txt``, the router's dictionary of the fleet's users).

    ``tls_dir``: the folder of ``ground-station certs`` (always needed: user/password goes
    over TLS only). ``listen``: the router's ``tls/`` endpoint; ``connect``: the agents'
    endpoint, default ``tls/<the ground certificate's first name>:<listen port>``, whose
    host must be one of the certificate's names. ``agent_tls_dir``: where the agents find
    ``ca.pem`` and their certificate and key (default: ``tls_dir``, absolute)."""
    uav_ids = parse_uav_ids(uavs)
    try:
        keys = KeySpace(namespace)
    except ValueError as exc:
        raise InputError("command line", "--namespace", str(exc)) from None
    if tls_dir is None:
        raise InputError("command line", "--tls-dir", "missing: the folder written by "
                         "ground-station certs (user/password too must travel over TLS)")
    auth: Auth = "usrpwd" if users is not None else "mtls"
    tls_dir = tls_dir.resolve()
    needed = ["ca.pem", "ground.pem", "ground-key.pem"]
    if auth == "mtls":
        needed += [f"{uav_name(u)}{suffix}" for u in uav_ids for suffix in (".pem", "-key.pem")]
    for name in needed:
        if not (tls_dir / name).is_file():
            raise InputError(str(tls_dir / name), "--tls-dir", "missing (ground-station certs "
                             f"--out {tls_dir} --uavs {uavs} writes it)")
    _, port = _tls_endpoint("--listen", listen)
    try:
        ground_cert = x509.load_pem_x509_certificate((tls_dir / "ground.pem").read_bytes())
    except ValueError as exc:
        raise InputError(str(tls_dir / "ground.pem"), "--tls-dir", str(exc)) from None
    names = _ground_names(ground_cert)
    if connect is None:
        if not names:
            raise InputError(str(tls_dir / "ground.pem"), "--tls-dir",
                             "has no subjectAltName: agents cannot check the ground")
        host = names[0]
        connect = f"tls/{f'[{host}]' if ':' in host else host}:{port}"
    host, _ = _tls_endpoint("--connect", connect)
    if host.lower() not in [n.lower() for n in names]:
        raise InputError("command line", "--connect", f"host {host!r} is not a name of the "
                         f"ground certificate ({', '.join(names)}): TLS would refuse it")
    passwords = read_users(users, uav_ids) if users is not None else {}
    agent_dir = agent_tls_dir if agent_tls_dir is not None else tls_dir

    files: list[tuple[Path, bytes, int]] = []
    users_copy = out.resolve() / "users.txt"
    if auth == "usrpwd":
        lines = "".join(f"{user}:{pw}\n" for user, pw in passwords.items())
        files.append((users_copy, lines.encode(), 0o600))
    files.append((out / "ground.json5", _dump(ground_config(
        keys, uav_ids, auth, listen=listen, ca=str(tls_dir / "ca.pem"),
        cert=str(tls_dir / "ground.pem"), key=str(tls_dir / "ground-key.pem"),
        users_file=str(users_copy) if auth == "usrpwd" else None)), 0o644))
    for uav in uav_ids:
        name = uav_name(uav)
        doc = agent_config(uav, auth, connect=connect, ca=str(agent_dir / "ca.pem"),
                           cert=str(agent_dir / f"{name}.pem") if auth == "mtls" else None,
                           key=str(agent_dir / f"{name}-key.pem") if auth == "mtls" else None,
                           password=passwords.get(name))
        # A password inside: for the agent's eyes only.
        files.append((out / f"{name}.json5", _dump(doc), 0o600 if auth == "usrpwd" else 0o644))
    existing = [p.name for p, _, _ in files if p.exists() or p.is_symlink()]
    if existing and not force:
        raise InputError(str(out), "--force", f"would overwrite {', '.join(existing)}: give "
                         "--force to replace them")
    _out_folder(out)
    for path, data, mode in files:
        try:
            _write_file(path, data, mode)
        except OSError as exc:
            raise InputError(str(path), "--out", f"cannot write: {exc.strerror}") from None
    return [p for p, _, _ in files]
