"""The python-can bus of a HIL CAN link, opened the same way by the emulator and the driver."""
from __future__ import annotations

import os
import socket
import sys

# Linux delivers a datagram for a multicast group to every socket bound to its port unless the
# socket opts out: python-can binds ("", port) and does not, so without this a bus on another group
# of the same port hears this rig's frames. BSD stacks (macOS) filter by the socket's own groups.
_MULTICAST_ALL = {socket.AF_INET: (socket.IPPROTO_IP, getattr(socket, "IP_MULTICAST_ALL", 49)),
                  socket.AF_INET6: (socket.IPPROTO_IPV6, getattr(socket, "IPV6_MULTICAST_ALL", 29))}


def open_bus(interface: str, channel: str, **kwargs):
    """A python-can bus, opened the same way by the emulator and the driver.

    udp_multicast (the cross-process CAN link that needs no kernel module) gets `port` and two fixes:
    on Linux its socket hears its own group only, and it drops the frames it sent itself, which
    multicast loops back to the sender. Raises what python-can raises; a missing msgpack (a core
    dependency, but an install may lack it) as ImportError naming it."""
    import can

    if interface != "udp_multicast":
        return can.Bus(interface=interface, channel=channel, **kwargs)
    try:
        import msgpack  # noqa: F401  (python-can needs it here and says so less clearly)
    except ImportError:
        raise ImportError("the udp_multicast interface needs msgpack: pip install msgpack") from None
    return _own_group_bus()(channel, **kwargs)


_OwnGroupBus = None


def _own_group_bus():
    global _OwnGroupBus
    if _OwnGroupBus is not None:
        return _OwnGroupBus
    from can.interfaces.udp_multicast import UdpMulticastBus

    class OwnGroupBus(UdpMulticastBus):
        """python-can 4.x's udp_multicast (pinned <5 in pyproject) limited to its group, without its echo.

        Every frame it sends carries, in python-can's `channel` field (which the interface packs
        with the frame), a token of this bus; a received frame with that token is its own."""

        def __init__(self, channel, **kwargs):
            super().__init__(channel, **kwargs)
            self._token = f"maglev-{os.getpid()}-{id(self):x}"
            sock = self._multicast._socket
            if sys.platform.startswith("linux"):
                level, opt = _MULTICAST_ALL[sock.family]
                try:
                    sock.setsockopt(level, opt, 0)
                except OSError as exc:   # IPv6 before Linux 4.20: another rig's frames would pass as ours
                    self.shutdown()
                    raise OSError(f"udp_multicast:{channel}: this kernel cannot keep the bus to its own "
                                  f"group ({exc}); use an IPv4 group") from exc

        def send(self, msg, timeout=None):
            msg.channel = self._token
            super().send(msg, timeout)

        def _recv_internal(self, timeout):
            msg, filtered = super()._recv_internal(timeout)
            if msg is not None and msg.channel == self._token:
                return None, False   # python-can's recv then waits on for what is left of its timeout
            return msg, filtered

    _OwnGroupBus = OwnGroupBus
    return OwnGroupBus
