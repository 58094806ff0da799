"""Who may reach the Dask scheduler a sweep uses.

A Dask scheduler and its workers run whatever pickled task they are sent, so anyone who
can connect to them can run code as the user. Hence: a LocalCluster listens on the
loopback address only (scheduler, nannies, workers) with no dashboard; a remote
scheduler is reached over TLS (`--dask-tls CA CERT KEY`, or Dask's own security
configuration), and plain TCP is accepted only to a loopback address unless the user
says `--dask-insecure-plaintext`.
"""

from __future__ import annotations

import ipaddress
import socket
from typing import Any
from urllib.parse import urlsplit

LOOPBACK_HOST = "127.0.0.1"


class InsecureAddress(ValueError):
    """A scheduler address this sweep refuses to use as given; str() is one line."""


def is_loopback(host: str) -> bool:
    """Whether every address `host` resolves to is a loopback address."""
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


def check_address(address: str, tls: tuple[str, str, str] | None, insecure: bool) -> str:
    """The address with its scheme (tcp:// by default), or InsecureAddress."""
    full = address if "://" in address else f"tcp://{address}"
    parts = urlsplit(full)
    if parts.scheme not in ("tcp", "tls") or not parts.hostname:
        raise InsecureAddress(f"--dask {address}: expected tcp://HOST:PORT or tls://HOST:PORT")
    if parts.scheme == "tls" and tls is None and not _tls_configured():
        raise InsecureAddress(f"--dask {address}: a tls:// scheduler needs --dask-tls CA CERT "
                              "KEY (or distributed.comm.tls in Dask's configuration)")
    if parts.scheme == "tcp" and tls is not None:
        raise InsecureAddress(f"--dask {address}: --dask-tls needs a tls:// address")
    if parts.scheme == "tcp" and not insecure and not is_loopback(parts.hostname):
        raise InsecureAddress(
            f"--dask {address}: plain TCP to a scheduler that is not on this machine lets "
            "anyone on the network run code through it; use tls:// with --dask-tls CA CERT "
            "KEY, or say --dask-insecure-plaintext")
    return full


def _tls_configured() -> bool:
    import dask

    return bool(dask.config.get("distributed.comm.tls.client.cert", None)
                or dask.config.get("distributed.comm.tls.cert", None))


def security(tls: tuple[str, str, str] | None) -> Any:
    """Dask Security for mutual TLS from CA, certificate and key files, or None (then a
    tls:// address uses Dask's configuration, `distributed.comm.tls`)."""
    if tls is None:
        return None
    from distributed.security import Security

    ca, cert, key = tls
    return Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key,
                    require_encryption=True)


__all__ = ["InsecureAddress", "LOOPBACK_HOST", "check_address", "is_loopback", "security"]
