"""A lab's certificates for multi-host runs: one CA, one leaf certificate per process identity.

Zenoh's TLS with client certificates is the identity of every peer (docs/security.md): a peer
without a certificate from the lab's CA forms no session, and each certificate's common name,
`<role>/<name>`, is what the access-control rules of every peer match. The folder holds:

| file | what | who needs it |
|---|---|---|
| `ca.pem` | the lab CA's certificate | every machine |
| `ca.key` | the CA's private key | only the machine that issues (keep it off the others) |
| `<role>.<name>.pem`, `.key` | a leaf certificate and its key | the process that runs as it |
| `issued.json` | every issued common name and its role | every machine (the ACL lists them) |

Leaf certificates carry serverAuth and clientAuth usages (in peer mode each side is both) and
subjectAltNames for the host names and addresses given: Zenoh checks the name a peer connects
to against the SANs, not the common name. Made with the `cryptography` package; nothing here is
home-made crypto.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROLES = ("learner", "worker", "teleop", "operator")
CA_CERT, CA_KEY, REGISTRY = "ca.pem", "ca.key", "issued.json"
NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


@dataclass(frozen=True)
class Identity:
    """One issued certificate: the files a process opens its Zenoh session with."""

    role: str
    name: str
    cert: Path
    key: Path
    ca: Path

    @property
    def common_name(self) -> str:
        return common_name(self.role, self.name)


def common_name(role: str, name: str) -> str:
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    if not name or not set(name) <= NAME_CHARS or len(name) > 48:
        raise ValueError(f"certificate name {name!r} must be 1-48 letters, digits, '_' or '-'")
    return f"{role}/{name}"


def _now() -> datetime.datetime:
    return datetime.datetime.now(datetime.timezone.utc)


def _write_private(path: Path, data: bytes) -> None:
    """A key file readable by its owner alone, never left half-written."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _key_pem(key) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())


def init_ca(folder: str | Path, name: str = "rcgrasp lab CA", days: int = 3650) -> Path:
    """Create the lab CA in `folder` (refuses to replace one: every certificate it issued would
    stop being trusted); returns the CA certificate's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if (folder / CA_CERT).exists() or (folder / CA_KEY).exists():
        raise ValueError(f"{folder} already holds a CA ({CA_CERT}/{CA_KEY}); issue certificates from it, or pick "
                         "another folder for a new lab")
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(_now() - datetime.timedelta(minutes=5))
            .not_valid_after(_now() + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .sign(key, hashes.SHA256()))
    _write_private(folder / CA_KEY, _key_pem(key))
    (folder / CA_CERT).write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    (folder / REGISTRY).write_text("{}\n")
    return folder / CA_CERT


LOOPBACK_HOSTS = ("localhost", "127.0.0.1")


def issue(folder: str | Path, role: str, name: str, hosts: tuple[str, ...] = (), days: int = 825) -> Identity:
    """Issue the leaf certificate `<role>/<name>` from the CA in `folder`, valid for `hosts` (DNS
    names or IP addresses) and loopback (a learner's own workers connect to it there), and record
    it in `issued.json`."""
    folder = Path(folder)
    cn = common_name(role, name)
    try:
        ca_key = serialization.load_pem_private_key((folder / CA_KEY).read_bytes(), password=None)
        ca_cert = x509.load_pem_x509_certificate((folder / CA_CERT).read_bytes())
    except FileNotFoundError:
        raise ValueError(f"{folder} holds no CA: create one with `rcgrasp certs init {folder}`") from None
    sans = _subject_alt_names((*LOOPBACK_HOSTS, *hosts))
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(_now() - datetime.timedelta(minutes=5)).not_valid_after(_now() + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    identity = _identity(folder, role, name)
    _write_private(identity.key, _key_pem(key))
    identity.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    registry = issued(folder)
    registry[cn] = role
    (folder / REGISTRY).write_text(json.dumps(registry, indent=1, sort_keys=True) + "\n")
    return identity


def _identity(folder: Path, role: str, name: str) -> Identity:
    common_name(role, name)
    return Identity(role, name, folder / f"{role}.{name}.pem", folder / f"{role}.{name}.key", folder / CA_CERT)


def issued(folder: str | Path) -> dict[str, str]:
    """Every common name issued from the lab's CA, with its role (`issued.json`)."""
    path = Path(folder) / REGISTRY
    try:
        registry = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{folder} holds no {REGISTRY}: copy it from the machine that issues the certificates") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    if not isinstance(registry, dict) or not all(isinstance(k, str) and v in ROLES for k, v in registry.items()):
        raise ValueError(f"{path}: must map common names to roles {ROLES}")
    return registry


def identity(folder: str | Path, role: str, name: str | None = None) -> Identity:
    """The certificate a process of `role` opens its session with: `<role>.<name>.pem` in
    `folder`, or the only one of that role there when `name` is None."""
    folder = Path(folder)
    if name is None:
        mine = sorted(p.name[len(role) + 1:-4] for p in folder.glob(f"{role}.*.pem"))
        if len(mine) != 1:
            raise ValueError(f"{folder} holds {len(mine)} {role} certificates ({mine}); name the one to use "
                             f"(--tls-name), or issue one with `rcgrasp certs issue {folder} --role {role} --name NAME`")
        name = mine[0]
    found = _identity(folder, role, name)
    for path in (found.ca, found.cert, found.key):
        if not path.is_file():
            raise ValueError(f"{path} is missing: the {role} '{name}' needs the lab's {CA_CERT} and its own "
                             f"certificate and key (`rcgrasp certs issue {folder} --role {role} --name {name}`)")
    return found


def _subject_alt_names(hosts) -> list:
    """IP addresses as such, anything else as a DNS name (TLS name checks read these, not the CN)."""
    sans = []
    for host in dict.fromkeys(hosts):
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            sans.append(x509.DNSName(host))
    return sans


def self_signed(folder: str | Path, hosts: tuple[str, ...] = (), days: int = 825) -> tuple[Path, Path]:
    """The operator page's HTTPS certificate (WebXR needs a secure context on a LAN): made on
    first use in `folder`, kept while it covers `hosts`, remade when a new host is asked for.
    Browsers show a warning once per certificate; accept it on the headset and it stays."""
    folder = Path(folder).expanduser()
    folder.mkdir(parents=True, exist_ok=True)
    cert_path, key_path = folder / "web.pem", folder / "web.key"
    wanted = list(dict.fromkeys((*LOOPBACK_HOSTS, *hosts)))
    if cert_path.exists() and key_path.exists():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        have = {str(v) for v in sans.get_values_for_type(x509.DNSName) + sans.get_values_for_type(x509.IPAddress)}
        if set(wanted) <= have and cert.not_valid_after_utc > _now() + datetime.timedelta(days=1):
            return cert_path, key_path
    sans = _subject_alt_names(wanted)
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "rcgrasp operator page")])
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(_now() - datetime.timedelta(minutes=5))
            .not_valid_after(_now() + datetime.timedelta(days=days))
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
            .sign(key, hashes.SHA256()))
    _write_private(key_path, _key_pem(key))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path
