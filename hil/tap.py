"""A live stream that never blocks the process that sends it: one flat JSON object per UDP datagram.

    tap = UdpTap(("127.0.0.1", 9870))
    tap.send({"timestamp": t, "h_true": h, ...})      # numbers only; NaN and inf fields are left out
    tap.counts                                          # {"sent": n, "errors": m}

The socket is unconnected and non-blocking, and every datagram goes out with sendto: a connected UDP
socket reports an ICMP port-unreachable from an earlier datagram as ECONNREFUSED on the next send,
an unconnected one never does, so a viewer that is not (or no longer) listening costs nothing. A
send that fails anyway (a full socket buffer, an unreachable network) is counted, never raised.

The objects are what PlotJuggler's UDP server reads with its JSON parser: a ``timestamp`` field in
seconds (its "use field as timestamp" option), every other numeric field a series. Strict JSON has
no NaN, and PlotJuggler stops its server on a message it cannot parse, so non-finite values are
omitted rather than sent; the datagrams stay far below its 2048-byte receive buffer.

Used by the emulator for its truth stream (``maglev hil serve --tap``) and by maglev.scope.tap's
publisher of a run.
"""
from __future__ import annotations

import json
import math
import socket


class UdpTap:
    """JSON datagrams to one IPv4 address (a (host, port) already resolved to a numeric host)."""

    def __init__(self, address):
        self.address = address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.counts = {"sent": 0, "errors": 0}
        self._encode = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode

    def send(self, fields) -> None:
        data = self._encode({k: v for k, v in fields.items() if math.isfinite(v)}).encode()
        try:
            self.sock.sendto(data, self.address)
        except OSError:
            self.counts["errors"] += 1
        else:
            self.counts["sent"] += 1

    def close(self) -> None:
        self.sock.close()
