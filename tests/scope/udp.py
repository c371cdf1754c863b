"""UDP helpers of the scope tests: a listener on a free loopback port, a port nobody listens on, and
draining what came (strict JSON, as PlotJuggler parses it)."""
from __future__ import annotations

import json
import select
import socket

GUARD_S = 20.0


def listener():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(("127.0.0.1", 0))
    return sock, sock.getsockname()[1]


def closed_port():
    sock, port = listener()
    sock.close()
    return port


def drain(sock, want=None):
    """Datagrams waiting on ``sock`` (with ``want``: until that many came, within the guard)."""
    out = []
    while want is None or len(out) < want:
        if not select.select([sock], [], [], 0.0 if want is None else GUARD_S)[0]:
            break
        out.append(json.loads(sock.recv(65536), parse_constant=_no_constant))
    return out


def _no_constant(name):
    raise AssertionError(f"{name} in a datagram: not JSON, and PlotJuggler stops on it")
