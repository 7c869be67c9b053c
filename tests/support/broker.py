"""A real mosquitto for the MQTT security and broker-fault tests (not a test module).

The broker runs on a free loopback port with ``allow_anonymous false``, a password file and,
optionally, a TLS listener whose certificate is signed by a CA made here. The password file is
written in mosquitto's own ``$7$`` format (PBKDF2-SHA512, 101 iterations, as
``mosquitto_passwd`` writes it), so the tests need no ``mosquitto_passwd``.
"""

from __future__ import annotations

import base64
import datetime
import getpass
import hashlib
import ipaddress
import secrets
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

MOSQUITTO = Path("/usr/sbin/mosquitto")
USER = "fcs"


def password_line(user: str, password: str, salt: bytes) -> str:
    """One line of a mosquitto 2 password file for `user`."""
    digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, 101)
    return f"{user}:$7$101${base64.b64encode(salt).decode()}${base64.b64encode(digest).decode()}"


@dataclass(frozen=True)
class Tls:
    """PEM files: the CA, the broker's certificate and key, a client's certificate and key."""

    ca: Path
    cert: Path
    key: Path
    client_cert: Path
    client_key: Path


def make_tls(root: Path) -> Tls:
    """A self-signed CA and a certificate for 127.0.0.1 / localhost signed by it."""
    x509 = pytest.importorskip("cryptography.x509", reason="cryptography (a dev dependency) makes the test CA")
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    now = datetime.datetime.now(datetime.timezone.utc)

    def name(common: str):
        return x509.Name([x509.NameAttribute(x509.oid.NameOID.COMMON_NAME, common)])

    def signed(subject, public_key, issuer, issuer_key, extensions):
        builder = x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(public_key) \
            .serial_number(x509.random_serial_number()) \
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
        for extension, critical in extensions:
            builder = builder.add_extension(extension, critical=critical)
        return builder.sign(issuer_key, hashes.SHA256())

    ca_key, server_key, client_key = (ec.generate_private_key(ec.SECP256R1()) for _ in range(3))
    ca = signed(name("fcservice test CA"), ca_key.public_key(), name("fcservice test CA"), ca_key,
                [(x509.BasicConstraints(ca=True, path_length=None), True),
                 (x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                key_encipherment=False, data_encipherment=False, key_agreement=False,
                                encipher_only=False, decipher_only=False), True),
                 (x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)])
    server = signed(name("localhost"), server_key.public_key(), ca.subject, ca_key,
                    [(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                   x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), False),
                     (x509.BasicConstraints(ca=False, path_length=None), True),
                     (x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]), False),
                     (x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False)])
    client = signed(name(USER), client_key.public_key(), ca.subject, ca_key,
                    [(x509.BasicConstraints(ca=False, path_length=None), True),
                     (x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.CLIENT_AUTH]), False),
                     (x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False)])
    tls = Tls(root / "ca.pem", root / "server.pem", root / "server.key", root / "client.pem", root / "client.key")
    for path, certificate in ((tls.ca, ca), (tls.cert, server), (tls.client_cert, client)):
        path.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    for path, key in ((tls.key, server_key), (tls.client_key, client_key)):
        path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    return tls


@dataclass
class Broker:
    """A mosquitto process with a password file; `password_file` is what a client reads."""

    port: int
    root: Path
    password: str
    tls: Tls | None = None
    client_certificates: bool = False  # TLS: let in only clients with a certificate from the CA
    process: subprocess.Popen | None = None

    @property
    def password_file(self) -> Path:
        return self.root / "mqtt_password"

    @property
    def url(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://127.0.0.1:{self.port}"

    def start(self) -> None:
        """Start (or restart, on the same port) and wait until it listens."""
        if not MOSQUITTO.exists():
            pytest.skip(f"{MOSQUITTO} is not installed")
        self.root.mkdir(parents=True, exist_ok=True)
        self.password_file.write_text(self.password + "\n")
        (self.root / "passwd").write_text(password_line(USER, self.password, secrets.token_bytes(12)) + "\n")
        lines = [f"listener {self.port} 127.0.0.1", "allow_anonymous false",
                 f"password_file {self.root / 'passwd'}", "persistence false",
                 # Started as root, mosquitto drops to its own user, which cannot read pytest's
                 # private temporary folders: stay the user we are.
                 f"user {getpass.getuser()}", f"log_dest file {self.root / 'mosquitto.log'}", "log_type all"]
        if self.tls is not None:
            lines += [f"cafile {self.tls.ca}", f"certfile {self.tls.cert}", f"keyfile {self.tls.key}",
                      f"require_certificate {str(self.client_certificates).lower()}"]
        (self.root / "mosquitto.conf").write_text("\n".join(lines) + "\n")
        self.process = subprocess.Popen([str(MOSQUITTO), "-c", str(self.root / "mosquitto.conf")],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 10.0
        while f":{self.port:04X} 00000000:0000 0A" not in Path("/proc/net/tcp").read_text():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"mosquitto did not start: {self.log()[-500:]}")
            time.sleep(0.05)

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)

    def log(self) -> str:
        path = self.root / "mosquitto.log"
        return path.read_text(errors="replace") if path.exists() else ""

