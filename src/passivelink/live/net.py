"""Addresses and UDP sockets of the live processes (no numerical imports: the proxy starts fast)."""

from __future__ import annotations

import math
import socket

RECV_BUFFER_BYTES = 4 * 1024 * 1024  # a 1 s stall queues ~1000 datagrams; the default buffer holds fewer


def parse_addr(text: str) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port). Raises ValueError with a one-line reason."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"address {text!r}: expected HOST:PORT")
    host = host.strip("[]")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"address {text!r}: port must be an integer") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"address {text!r}: port must be in 0..65535")
    return host, p


def parse_window(text: str) -> tuple[float, float]:
    """'AT:DURATION' [s] -> (at, duration): an injected stall or a proxy outage."""
    at, sep, dur = text.partition(":")
    try:
        a, d = float(at), float(dur)
    except ValueError:
        raise ValueError(f"window {text!r}: expected AT_S:DURATION_S, e.g. 1.0:0.05") from None
    if not sep or a < 0 or d <= 0 or not (math.isfinite(a) and math.isfinite(d)):
        raise ValueError(f"window {text!r}: expected AT_S:DURATION_S with AT >= 0 and DURATION > 0")
    return a, d


def open_socket(listen: tuple[str, int] | None = None, fd: int | None = None) -> socket.socket:
    """Non-blocking UDP socket bound to `listen`, or adopted from an inherited, bound fd."""
    if fd is not None:
        s = socket.socket(fileno=fd)
    else:
        family = socket.AF_INET6 if ":" in listen[0] else socket.AF_INET
        s = socket.socket(family, socket.SOCK_DGRAM)
        s.bind(listen)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_BYTES)
    except OSError:
        pass
    s.setblocking(False)
    return s


def resolve(addr: tuple[str, int]) -> tuple:
    """Resolve once at start-up (a name lookup per packet would cost milliseconds)."""
    info = socket.getaddrinfo(addr[0], addr[1], type=socket.SOCK_DGRAM)
    return info[0][4]
