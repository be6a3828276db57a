"""Issue 20: the cluster recipe of docs/studies.md, secured. A scheduler bound to loopback with TLS
(`dask scheduler --host 127.0.0.1 --protocol tls --tls-ca-file --tls-cert --tls-key`) and a worker
with the same certificates, from a CA made here (``cryptography``); `wpl-mbd sweep --scheduler
dask.yaml` takes the client's TLS settings from that Dask config file (``distributed.comm.tls.*``,
which ``distributed.Security()`` reads). A client without a certificate is refused."""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from studies_helpers import write_study

pytest.importorskip("distributed")
x509 = pytest.importorskip("cryptography.x509")

from cryptography.hazmat.primitives import hashes, serialization  # noqa: E402
from cryptography.hazmat.primitives.asymmetric import ec  # noqa: E402
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID  # noqa: E402

from wpl_mbd.cli import main  # noqa: E402
from wpl_mbd.studies.cases import expand  # noqa: E402
from wpl_mbd.studies.sweep import run_study  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BODY = """
[[vary]]
key = "human.stiffness_N_per_m"
values = [10.0]
"""


def _name(cn: str):
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def make_pki(folder: Path) -> dict[str, Path]:
    """A CA and one certificate it signs for 127.0.0.1 (server and client use), as PEM files."""
    now = datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        x509.CertificateBuilder()
        .subject_name(_name("wpl-mbd test CA"))
        .issuer_name(_name("wpl-mbd test CA"))
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(True, False, False, False, False, True, True, False, False), critical=True
        )  # digital signature, cert sign, CRL sign
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name("127.0.0.1"))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1")), x509.DNSName("localhost")]),
            critical=False,
        )
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    files = {"ca": folder / "ca.pem", "cert": folder / "node.pem", "key": folder / "node.key"}
    files["ca"].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    files["cert"].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    files["key"].write_bytes(
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    files["key"].chmod(0o600)
    return files


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(scheduler file, PEM files): a TLS scheduler on 127.0.0.1 and one worker, as docs/studies.md starts them."""
    from conftest import measure_pace

    folder = tmp_path_factory.mktemp("tls")
    pki = make_pki(folder)
    tls = ["--tls-ca-file", str(pki["ca"]), "--tls-cert", str(pki["cert"]), "--tls-key", str(pki["key"])]
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    sched_file = folder / "scheduler.json"
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--protocol", "tls"]
                + ["--no-dashboard", "--scheduler-file", str(sched_file), *tls],
                cwd=folder,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        end = time.monotonic() + 120 * measure_pace()
        while not sched_file.is_file() and time.monotonic() < end and procs[0].poll() is None:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--nworkers", "1"]
                + ["--host", "127.0.0.1", "--no-dashboard", *tls],
                cwd=ROOT,
                env=dict(env, DASK_DISTRIBUTED__WORKER__DAEMON="False"),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        yield sched_file, pki
    finally:
        for proc in reversed(procs):
            _end(proc)


def dask_yaml(folder: Path, address: str, pki: dict[str, Path]) -> Path:
    path = folder / "dask.yaml"
    path.write_text(
        f"scheduler-address: {address}\n"
        "distributed:\n"
        "  comm:\n"
        "    require-encryption: true\n"
        "    tls:\n"
        f"      ca-file: {pki['ca']}\n"
        "      client:\n"
        f"        cert: {pki['cert']}\n"
        f"        key: {pki['key']}\n"
    )
    return path


def test_the_scheduler_listens_on_loopback_with_tls_only(cluster):
    sched_file, _ = cluster
    address = json.loads(sched_file.read_text())["address"]
    assert address.startswith("tls://127.0.0.1:")


def test_a_sweep_runs_on_the_tls_scheduler_with_the_settings_of_a_dask_config_file(cluster, tmp_path, monkeypatch):
    for k in [k for k in os.environ if k.startswith("DASK_DISTRIBUTED__COMM")]:
        monkeypatch.delenv(k)
    sched_file, pki = cluster
    address = json.loads(sched_file.read_text())["address"]
    study = expand(write_study(tmp_path, BODY))
    outcome = run_study(study, tmp_path / "out", scheduler=str(dask_yaml(tmp_path, address, pki)), progress=False)
    assert (outcome.ran, outcome.failed) == (1, 0)
    import dask

    assert dask.config.get("distributed.comm.tls.ca-file", None) is None  # the file's settings held for the run only


def test_a_tls_scheduler_without_client_settings_is_one_line(cluster, tmp_path, capsys, monkeypatch):
    for k in [k for k in os.environ if k.startswith("DASK_DISTRIBUTED__COMM")]:
        monkeypatch.delenv(k)
    sched_file, _ = cluster
    study = write_study(tmp_path, BODY)
    code = main(["sweep", str(study), "--out", str(tmp_path / "out"), "--scheduler", str(sched_file), "--no-progress"])
    cap = capsys.readouterr()
    lines = [line for line in cap.err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1, cap.err
    assert lines[0].startswith(f"error: {sched_file}: distributed.comm.tls.ca-file: a tls:// scheduler")


def test_a_missing_certificate_file_is_one_line(cluster, tmp_path, capsys):
    sched_file, pki = cluster
    address = json.loads(sched_file.read_text())["address"]
    config = dask_yaml(tmp_path, address, {**pki, "cert": tmp_path / "gone.pem"})
    study = write_study(tmp_path, BODY)
    code = main(["sweep", str(study), "--out", str(tmp_path / "out"), "--scheduler", str(config), "--no-progress"])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2 and lines == [
        f"error: {config}: distributed.comm.tls.client.cert = '{tmp_path / 'gone.pem'}': no such file "
        "(a PEM file for the scheduler's TLS)"
    ]


def test_a_client_without_a_certificate_is_refused(cluster):
    """Mutual TLS: reaching the scheduler's port is not enough to submit code to its workers. A TLS
    client that trusts the CA but shows no certificate of its own (Python's ssl, not Dask, which
    refuses to try) completes no exchange: the scheduler ends the connection."""
    import socket
    import ssl

    sched_file, pki = cluster
    address = json.loads(sched_file.read_text())["address"]
    host, port = address.removeprefix("tls://").rsplit(":", 1)
    ctx = ssl.create_default_context(cafile=str(pki["ca"]))
    ctx.check_hostname = False
    with socket.create_connection((host, int(port)), timeout=30) as raw:
        with pytest.raises((ssl.SSLError, ConnectionError)):  # e.g. SSLEOFError: closed in the handshake
            with ctx.wrap_socket(raw, server_hostname=host) as tls:
                tls.sendall(b"\x00" * 8)  # TLS 1.3 checks the client's certificate after the handshake
                if tls.recv(1) == b"":  # closed without a word: refused as well
                    raise ConnectionResetError("the scheduler closed the connection")
    # and with the certificate the same handshake succeeds (the check above is the certificate's)
    ctx.load_cert_chain(str(pki["cert"]), str(pki["key"]))
    with socket.create_connection((host, int(port)), timeout=30) as raw, ctx.wrap_socket(raw, server_hostname=host):
        pass
