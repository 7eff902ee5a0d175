"""MAVLink 2 over one non-blocking UDP socket, one datagram at a time.

pymavlink's own UDP connection feeds every datagram into one stream parser,
so a frame cut short in one datagram swallows the start of the next
datagram's frames. Here every datagram is framed on its own: the bytes are
scanned for a protocol marker, the frame length is read from its header, and
the frame is decoded (CRC checked) with :meth:`MAVLink.decode`, which keeps no
state between calls; a frame that does not decode is skipped one byte at a
time to the next marker. Nothing is carried from one datagram to the next.

Input is bounded per :meth:`UdpTransport.receive`: at most
``max_datagrams`` datagrams and about ``max_bytes`` bytes; what is left stays
in the socket's buffer for the next call (the kernel drops what overflows
it). Every drop is counted in :attr:`UdpTransport.stats`.

Ground stations are answered where they are heard from: the peer table maps
a source address to the time it was last heard and its system id; a peer not
heard for ``peer_timeout_s`` is dropped. Configured endpoints are sent to
always. The wall clock is never read: ``t`` is the caller's time.
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

Address = tuple[str, int]

_V1, _V2 = mavlink2.PROTOCOL_MARKER_V1, mavlink2.PROTOCOL_MARKER_V2
_MARKERS = bytes((_V1, _V2))
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_RECV_BUF = 65536

#: the counters :attr:`UdpTransport.stats` holds (all cumulative)
STAT_KEYS = ("rx_datagrams", "rx_bytes", "rx_msgs", "rx_bad_crc", "rx_truncated",
             "rx_junk_bytes", "rx_unknown_msgid", "rx_limited_polls", "rx_errors",
             "rx_empty_datagrams", "tx_msgs", "tx_datagrams", "tx_bytes", "tx_errors",
             "peers_added", "peers_expired")


@dataclass
class Peer:
    """A ground station heard on the link."""

    address: Address
    last_heard_t: float
    sysid: int
    compid: int


class UdpTransport:
    """One UDP socket: bounded per-datagram receive, send to endpoints and peers.

    Parameters
    ----------
    bind : (host, port)
        Local address; port 0 picks a free one (tests). See :attr:`address`.
    endpoints : list of (host, port)
        Always sent to.
    sysid, compid : int
        This vehicle's MAVLink system and component id (the encoder's source).
    max_datagrams, max_bytes : int
        Input bound per :meth:`receive`.
    peer_timeout_s : float
        A peer not heard for this long is no longer sent to.
    """

    def __init__(self, bind: Address, endpoints: list[Address], sysid: int, compid: int = 1,
                 max_datagrams: int = 64, max_bytes: int = 65536,
                 peer_timeout_s: float = 10.0):
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.max_datagrams = int(max_datagrams)
        self.max_bytes = int(max_bytes)
        self.peer_timeout_s = float(peer_timeout_s)
        self.endpoints: list[Address] = [(str(h), int(p)) for h, p in endpoints]
        self.peers: dict[Address, Peer] = {}
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        #: the encoder: MAVLink 2 frames from (sysid, compid), its own sequence
        self.mav = mavlink2.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        # a separate decoder (decode() touches no sequence or buffer state)
        self._dec = mavlink2.MAVLink(None)
        self._buf = bytearray(_RECV_BUF)
        self._view = memoryview(self._buf)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setblocking(False)
            self.sock.bind((str(bind[0]), int(bind[1])))
        except OSError:
            self.sock.close()
            raise
        self._dests: list[Address] = list(self.endpoints)

    @property
    def address(self) -> Address:
        """The bound local address (host, port)."""
        return self.sock.getsockname()[:2]

    # ------------------------------------------------------------------ receive
    def receive(self, t: float) -> list[tuple[mavlink2.MAVLink_message, Address]]:
        """Read at most the per-poll bound of datagrams; return the messages in them.

        Never blocks. Each message comes with the address it came from; the
        peer table is updated for every datagram that held a valid frame.
        """
        out: list[tuple[mavlink2.MAVLink_message, Address]] = []
        st = self.stats
        nbytes = 0
        limited = True
        for _ in range(self.max_datagrams):
            if nbytes >= self.max_bytes:
                break
            try:
                n, addr = self.sock.recvfrom_into(self._buf)
            except (BlockingIOError, InterruptedError):
                limited = False
                break
            except OSError as exc:
                # ICMP errors reported on the socket (e.g. ECONNREFUSED) are not input
                st["rx_errors"] += 1
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    limited = False
                    break
                continue
            st["rx_datagrams"] += 1
            st["rx_bytes"] += n
            nbytes += n
            if n == 0:
                st["rx_empty_datagrams"] += 1
                continue
            addr = (addr[0], int(addr[1]))
            got = self._parse(bytes(self._view[:n]), addr, out)
            if got is not None:
                self._heard(addr, t, got.get_srcSystem(), got.get_srcComponent())
        if limited:
            st["rx_limited_polls"] += 1  # input may be waiting: read next poll
        return out

    def parse_datagram(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        """The valid messages in one datagram (counted like received ones)."""
        out: list = []
        self._parse(bytes(data), ("", 0), out)
        return [m for m, _ in out]

    def _parse(self, data: bytes, addr: Address, out: list) -> mavlink2.MAVLink_message | None:
        st = self.stats
        i, n = 0, len(data)
        last = None
        dec = self._dec
        while i < n:
            j = _find_marker(data, i)
            if j < 0:
                st["rx_junk_bytes"] += n - i
                break
            st["rx_junk_bytes"] += j - i
            i = j
            if data[i] == _V2:
                if n - i < 10:
                    st["rx_truncated"] += 1
                    break
                flen = data[i + 1] + 12 + (13 if data[i + 2] & _SIGNED else 0)
            else:
                if n - i < 6:
                    st["rx_truncated"] += 1
                    break
                flen = data[i + 1] + 8
            if i + flen > n:
                st["rx_truncated"] += 1
                i += 1  # a marker byte inside junk: look for a real frame after it
                continue
            try:
                msg = dec.decode(bytearray(data[i:i + flen]))
            except mavlink2.MAVError as exc:
                st["rx_bad_crc" if "CRC" in str(exc) else "rx_truncated"] += 1
                i += 1
                continue
            except Exception:  # a header pymavlink cannot unpack
                st["rx_truncated"] += 1
                i += 1
                continue
            if isinstance(msg, mavlink2.MAVLink_unknown):
                # no CRC_EXTRA for an unknown id: the frame cannot be verified. Skip
                # it whole only when a frame (or the datagram's end) follows it.
                st["rx_unknown_msgid"] += 1
                end = i + flen
                i = end if end == n or data[end] in _MARKERS else i + 1
                continue
            i += flen
            st["rx_msgs"] += 1
            out.append((msg, addr))
            last = msg
        return last

    def _heard(self, addr: Address, t: float, sysid: int, compid: int) -> None:
        p = self.peers.get(addr)
        if p is None:
            if sysid == self.sysid and compid == self.compid:
                return  # our own frames looped back: not a ground station
            self.peers[addr] = Peer(addr, t, sysid, compid)
            self.stats["peers_added"] += 1
            self._rebuild_dests()
        else:
            p.last_heard_t = t
            p.sysid, p.compid = sysid, compid

    def expire_peers(self, t: float) -> None:
        """Forget peers not heard for ``peer_timeout_s`` before ``t``."""
        old = [a for a, p in self.peers.items() if t - p.last_heard_t > self.peer_timeout_s]
        for a in old:
            del self.peers[a]
            self.stats["peers_expired"] += 1
        if old:
            self._rebuild_dests()

    def _rebuild_dests(self) -> None:
        d = list(self.endpoints)
        for a in self.peers:
            if a not in d:
                d.append(a)
        self._dests = d

    # --------------------------------------------------------------------- send
    def send(self, msg: mavlink2.MAVLink_message, to: Address | None = None) -> None:
        """Pack one message (MAVLink 2, next sequence number) and send it.

        ``to=None``: to every endpoint and every peer; else to that address.
        Send errors (a full buffer, an unreachable port) are counted, not raised.
        """
        mav = self.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256  # pymavlink advances it only in MAVLink.send()
        st = self.stats
        st["tx_msgs"] += 1
        for a in (self._dests if to is None else (to,)):
            try:
                self.sock.sendto(buf, a)
                st["tx_datagrams"] += 1
                st["tx_bytes"] += len(buf)
            except OSError:
                st["tx_errors"] += 1

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self.sock.close()


def _find_marker(data: bytes, i: int) -> int:
    a = data.find(_MARKERS[1], i)
    b = data.find(_MARKERS[0], i)
    if a < 0:
        return b
    if b < 0:
        return a
    return min(a, b)
