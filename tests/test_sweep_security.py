"""Sweeps on Dask let no one in: a LocalCluster on loopback only, TLS to a remote
scheduler, plain TCP to another machine refused, an unreachable scheduler is bad input."""

from __future__ import annotations

import datetime
import ipaddress
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest

from testbench.parallel.dask_security import InsecureAddress, check_address, is_loopback

ROOT = Path(__file__).resolve().parents[1]
GRID = """
[sweep]
scenarios = ["I"]
controllers = ["pi"]
seeds = { first = 1, count = %d }
"""
VOLATILE = ["wall_s", "host", "attempts"]


def _grid(tmp_path: Path, n: int) -> Path:
    p = tmp_path / f"grid{n}.toml"
    p.write_text(GRID % n)
    return p


def _sweep(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbench.sweep", *args, "--no-figures"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_loopback_rule():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("127.3.4.5")
    assert not is_loopback("192.0.2.1") and not is_loopback("10.0.0.1")
    assert check_address("127.0.0.1:8786", None, False) == "tcp://127.0.0.1:8786"
    assert check_address("tls://192.0.2.1:8786", ("a", "b", "c"), False).startswith("tls://")
    with pytest.raises(InsecureAddress, match="--dask-insecure-plaintext"):
        check_address("tcp://192.0.2.1:8786", None, False)
    assert check_address("tcp://192.0.2.1:8786", None, True)  # said explicitly
    with pytest.raises(InsecureAddress, match="needs a tls://"):
        check_address("tcp://127.0.0.1:8786", ("a", "b", "c"), False)


def test_plain_tcp_to_another_machine_is_refused_before_connecting(tmp_path):
    # 192.0.2.1 is TEST-NET-1: the refusal comes before any connection is tried
    res = _sweep(str(_grid(tmp_path, 1)), "--out", str(tmp_path / "o"),
                 "--dask", "tcp://192.0.2.1:8786")
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "--dask-insecure-plaintext" in res.stderr and "Traceback" not in res.stderr


def test_unreachable_scheduler_is_bad_input(tmp_path):
    res = _sweep(str(_grid(tmp_path, 1)), "--out", str(tmp_path / "o"),
                 "--dask", f"tcp://127.0.0.1:{_free_port()}")
    assert res.returncode == 2 and res.stderr.startswith("error: --dask tcp://127.0.0.1:")
    assert res.stderr.count("\n") == 1 and "cannot connect" in res.stderr
    assert not (tmp_path / "o" / "runs.parquet").exists()


def _listening(root: psutil.Process) -> list[tuple[int, str, int]]:
    found = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            conns = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        found += [(proc.pid, c.laddr.ip, c.laddr.port) for c in conns
                  if c.status == psutil.CONN_LISTEN]
    return found


def test_local_cluster_listens_on_loopback_only(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "testbench.sweep", str(_grid(tmp_path, 12)),
                             "--out", str(out), "--dask-local", "2", "--no-figures"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while len(list((out / "runs").glob("*.parquet"))) < 1:  # the cluster is working
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() - t0 < 120
            time.sleep(0.05)
        sockets = _listening(psutil.Process(proc.pid))
    finally:
        stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    # scheduler, two nannies and two workers at least
    assert len(sockets) >= 5, sockets
    assert all(ipaddress.ip_address(ip).is_loopback for _, ip, _ in sockets), sockets
    assert "tcp://127.0.0.1:" in stdout  # the address, printed with the progress


def _certificates(folder: Path) -> dict[str, Path]:
    """A CA, and a certificate for the cluster and one for the client, signed by it."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.timezone.utc)

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def write(stem: str, cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> None:
        (folder / f"{stem}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        (folder / f"{stem}.key").write_bytes(key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption()))

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (x509.CertificateBuilder().subject_name(name("test CA")).issuer_name(name("test CA"))
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - datetime.timedelta(minutes=5))
          .not_valid_after(now + datetime.timedelta(days=1))
          .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
          .sign(ca_key, hashes.SHA256()))
    write("ca", ca, ca_key)
    for stem in ("cluster", "client"):
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(name(stem)).issuer_name(ca.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=1))
                .add_extension(x509.SubjectAlternativeName(
                    [x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
                .sign(ca_key, hashes.SHA256()))
        write(stem, cert, key)
    return {k: folder / k for k in ("ca", "cluster", "client")}


def _handshake(port: int, certs: dict[str, Path], with_client_cert: bool) -> str:
    """A raw TLS client to the scheduler: does it get through the handshake and a read?"""
    import ssl

    ctx = ssl.create_default_context(cafile=f"{certs['ca']}.pem")
    ctx.check_hostname = False
    if with_client_cert:
        ctx.load_cert_chain(f"{certs['client']}.pem", f"{certs['client']}.key")
    with socket.create_connection(("127.0.0.1", port), timeout=5) as raw:
        try:
            with ctx.wrap_socket(raw) as conn:
                conn.settimeout(1.0)
                try:  # TLS 1.3 reports a missing client certificate at the first read
                    first = conn.recv(1)  # Dask's comm handshake, or nothing yet
                except TimeoutError:
                    return "accepted"
                return "accepted" if first else "refused"
        except (ssl.SSLError, ConnectionError):
            return "refused"


def _wait_for_worker(address: str, certs: dict[str, Path]) -> None:
    from distributed import Client
    from distributed.security import Security

    sec = Security(tls_ca_file=str(certs["ca"]) + ".pem",
                   tls_client_cert=str(certs["client"]) + ".pem",
                   tls_client_key=str(certs["client"]) + ".key", require_encryption=True)
    t0 = time.monotonic()
    while True:
        try:
            with Client(address, security=sec, timeout="3s") as client:
                client.wait_for_workers(1, timeout=60)
                return
        except OSError:
            assert time.monotonic() - t0 < 60, "the TLS scheduler did not come up"
            time.sleep(0.2)


def test_tls_scheduler_gives_the_local_table_and_refuses_a_client_without_certificates(
        tmp_path):
    certs = _certificates(tmp_path)
    tls = [f"--tls-ca-file={certs['ca']}.pem", f"--tls-cert={certs['cluster']}.pem",
           f"--tls-key={certs['cluster']}.key"]
    port = _free_port()
    address = f"tls://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--protocol", "tls", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", *tls], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                       address, "--nworkers", "1", "--nthreads", "1",
                                       "--host", "127.0.0.1", "--no-dashboard", *tls],
                                      cwd=ROOT, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        _wait_for_worker(address, certs)
        grid = str(_grid(tmp_path, 3))
        client_tls = [f"{certs['ca']}.pem", f"{certs['client']}.pem", f"{certs['client']}.key"]
        res = _sweep(grid, "--out", str(tmp_path / "tls"), "--dask", address,
                     "--dask-tls", *client_tls)
        assert res.returncode == 0, res.stderr
        local = _sweep(grid, "--out", str(tmp_path / "local"), "--jobs", "2")
        assert local.returncode == 0, local.stderr
        table = pq.read_table(tmp_path / "tls" / "runs.parquet").drop_columns(VOLATILE)
        assert table.equals(pq.read_table(tmp_path / "local" / "runs.parquet")
                            .drop_columns(VOLATILE))
        # the scheduler refuses a TLS client without a certificate of its CA ...
        assert _handshake(port, certs, with_client_cert=True) == "accepted"
        assert _handshake(port, certs, with_client_cert=False) == "refused"
        # ... and the command refuses to try without one, or with plain TCP to the TLS port
        for refused, why in ((["--dask", address], "needs --dask-tls"),
                             (["--dask", f"tcp://127.0.0.1:{port}"], "cannot connect")):
            res = _sweep(grid, "--out", str(tmp_path / "refused"), *refused)
            assert res.returncode == 2, res.stdout
            assert why in res.stderr and res.stderr.count("\n") == 1, res.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
