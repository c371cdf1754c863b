"""The stream's format: where it goes (a tap URL, resolved once), and the object of one log row.

A datagram is one flat JSON object with a ``timestamp`` in seconds (maglev.hil.tap sends it), which
PlotJuggler's UDP server reads as it is. A run's objects carry the log's columns by their CSV names,
plus ``e`` and ``period_error_us`` (``datagram``); the emulator's carry its truth. docs/scope.md has
the fields.
"""
from __future__ import annotations

import math
import socket
from urllib.parse import parse_qsl

from maglev.firmware.period import LOG_COLUMNS
from maglev.options import OptionError

RUN_PORT = 9870          # PlotJuggler's UDP server's own default
HIL_PORT = 9871          # the emulator's truth stream
RATE_HZ = 200.0          # datagrams per second of stream time, by default
READY_S = 30.0           # how long a run waits for its scope process (matplotlib's first import is slow)


def port_number(text: str) -> int:
    """--port, --scope-port: a UDP port, 1..65535."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if not 1 <= v <= 65535:
        raise OptionError(f"must be a UDP port number 1..65535, got {text!r}")
    return v


class Target:
    """Where a tap sends: a resolved IPv4 (host, port) and the datagram rate."""

    def __init__(self, host, port, rate_hz=RATE_HZ):
        self.host, self.port, self.rate_hz = host, port, rate_hz

    @property
    def address(self):
        return (self.host, self.port)

    @property
    def url(self):
        return f"udp://{self.host}:{self.port}?rate={self.rate_hz:g}"


def tap_url(text: str) -> Target:
    """--tap: ``udp://HOST:PORT[?rate=HZ]`` (HOST an IPv4 address or a name, resolved once here, so
    that sending never waits for a resolver)."""
    scheme, sep, rest = text.partition("://")
    if not sep or scheme.lower() != "udp":
        raise OptionError(f"{text!r}: expected udp://HOST:PORT, e.g. udp://127.0.0.1:{RUN_PORT}")
    where, _, query = rest.partition("?")
    host, sep, port = where.rpartition(":")
    if not sep or not host:
        raise OptionError(f"{text!r}: expected udp://HOST:PORT, e.g. udp://127.0.0.1:{RUN_PORT}")
    try:
        port = port_number(port)
    except OptionError as exc:
        raise OptionError(f"{text!r}: the port {exc}") from None
    rate = RATE_HZ
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key != "rate":
            raise OptionError(f"{text!r}: unknown option {key!r}; valid: rate")
        try:
            rate = float(value)
        except ValueError:
            rate = math.nan
        if not (math.isfinite(rate) and 0.0 < rate <= 1e5):
            raise OptionError(f"{text!r}: rate must be datagrams per second, 0 < rate <= 100000, "
                              f"got {value!r}")
    try:
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise OptionError(f"{text!r}: cannot resolve the host {host!r} to an IPv4 address "
                          f"({exc})") from None
    return Target(info[0][4][0], port, rate)


def datagram(row, period_error):
    """The stream's object of one log row (LOG_COLUMNS order) and its slot's period error (s)."""
    d = {"timestamp": row[0]}
    d.update(zip(LOG_COLUMNS[1:], row[1:]))
    h_true = d["h_true"]
    d["e"] = (h_true if h_true == h_true else d["h_meas"]) - d["h_ref"]
    d["period_error_us"] = period_error * 1e6
    return d
