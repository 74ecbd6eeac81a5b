"""The lab's certificates: each names its role, serves both directions, and mistakes are named."""

from __future__ import annotations

import subprocess
import sys

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID

from ms_rcgrasp import certs


def test_issued_certificates_name_their_role_and_serve_both_directions(lab):
    cert = x509.load_pem_x509_certificate((lab / "worker.a.pem").read_bytes())
    assert cert.subject.rfc4514_string() == "CN=worker/a"
    usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert ExtendedKeyUsageOID.SERVER_AUTH in usages and ExtendedKeyUsageOID.CLIENT_AUTH in usages
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "localhost" in sans.get_values_for_type(x509.DNSName)
    assert (lab / "worker.a.key").stat().st_mode & 0o077 == 0  # the key is its owner's alone
    assert certs.issued(lab)["worker/b"] == "worker"


def test_certificate_mistakes_are_named(lab, tmp_path):
    with pytest.raises(ValueError, match="already holds a CA"):
        certs.init_ca(lab)
    with pytest.raises(ValueError, match="holds no CA"):
        certs.issue(tmp_path, "worker", "x")
    with pytest.raises(ValueError, match="role must be one of"):
        certs.issue(lab, "admin", "x")
    with pytest.raises(ValueError, match="letters, digits"):
        certs.issue(lab, "worker", "a/b")
    with pytest.raises(ValueError, match="2 worker certificates"):
        certs.identity(lab, "worker")
    assert certs.identity(lab, "learner").name == "main"
    with pytest.raises(ValueError, match="2 operator certificates"):
        certs.identity(lab, "operator")


def test_the_certs_command_makes_a_lab(tmp_path):
    def certs_cli(*args):
        return subprocess.run([sys.executable, "-m", "orchestrator", "certs", *args], capture_output=True, text=True,
                              timeout=60)

    assert certs_cli("init", str(tmp_path)).returncode == 0
    made = certs_cli("issue", str(tmp_path), "--role", "worker", "--name", "gpu1", "--host", "gpu1.lab", "--host", "10.0.0.7")
    assert made.returncode == 0, made.stderr
    cert = x509.load_pem_x509_certificate((tmp_path / "worker.gpu1.pem").read_bytes())
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"gpu1.lab", "localhost"} <= set(sans.get_values_for_type(x509.DNSName))
    assert {str(ip) for ip in sans.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "10.0.0.7"}
    again = certs_cli("init", str(tmp_path))
    assert again.returncode != 0 and "already holds a CA" in again.stderr and "Traceback" not in again.stderr
