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
import struct
from dataclasses import dataclass

import fastcrc
from pymavlink.dialects.v20 import common as mavlink2

from flightsw.link import signing

Address = tuple[str, int]

_V1, _V2 = mavlink2.PROTOCOL_MARKER_V1, mavlink2.PROTOCOL_MARKER_V2
_MARKERS = bytes((_V1, _V2))
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_RECV_BUF = 65536

#: the counters :attr:`UdpTransport.stats` holds (all cumulative). Every byte
#: received is in exactly one of rx_frame_bytes (CRC-valid frames, accepted or
#: not) and rx_junk_bytes (everything else: gaps, bytes skipped after a frame
#: that did not check or has an unknown id, cut-off tails, the rest of a
#: datagram beyond the frame budget).
#: Every CRC-valid frame is one of rx_msgs (passed on), rx_unsigned,
#: rx_bad_signature, rx_replayed, rx_old_timestamp (signing), rx_spoofed_sysid,
#: rx_looped_back, rx_msg_budget_drops (beyond the poll's message budget in a
#: datagram of many frames), rx_undecodable.
STAT_KEYS = ("rx_datagrams", "rx_bytes", "rx_msgs", "rx_frames", "rx_frame_bytes",
             "rx_bad_crc", "rx_truncated", "rx_junk_bytes", "rx_unknown_msgid",
             "rx_limited_polls", "rx_frame_budget_cuts", "rx_errors",
             "rx_empty_datagrams", "rx_unsigned", "rx_unsigned_allowed", "rx_bad_signature",
             "rx_replayed", "rx_old_timestamp", "rx_spoofed_sysid", "rx_looped_back",
             "rx_msg_budget_drops", "rx_undecodable", "rx_rate_limited", "tx_msgs",
             "tx_datagrams", "tx_bytes", "tx_errors", "peers_added", "peers_expired",
             "peers_refused")
#: the counters of frames refused after their CRC checked (a station's fault
#: or an attack, not line noise)
REJECT_KEYS = ("rx_unsigned", "rx_bad_signature", "rx_replayed", "rx_old_timestamp",
               "rx_spoofed_sysid")
#: marker, length, incompat flags, (compat, seq skipped), sysid, compid, msgid (24 bit)
_V2_HEADER = struct.Struct("<BBB2xBBHB")
#: marker, length, (seq skipped), sysid, compid, msgid
_V1_HEADER = struct.Struct("<BBxBBB")
#: the frame CRC (CRC-16/MCRF4XX, MAVLink's X.25): pymavlink's own C routine
_crc16 = fastcrc.crc16.mcrf4xx
#: each known message id's CRC_EXTRA byte (the dialect's; an unknown id has none)
_CRC_EXTRA = {mid: bytes((cls.crc_extra,)) for mid, cls in mavlink2.mavlink_map.items()}
_VERDICT_STAT = {signing.UNSIGNED: "rx_unsigned", signing.BAD_SIGNATURE: "rx_bad_signature",
                 signing.REPLAYED: "rx_replayed", signing.OLD_TIMESTAMP: "rx_old_timestamp"}


@dataclass(frozen=True)
class RateLimit:
    """Datagrams per source address: a token bucket each (HAL time), at most
    ``max_sources`` buckets (the one heard longest ago goes first)."""

    datagrams_per_s: float
    burst: float
    max_sources: int


class _Bucket:
    __slots__ = ("tokens", "t")

    def __init__(self, tokens: float, t: float):
        self.tokens = tokens
        self.t = t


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
    max_frames : int
        Frame budget per :meth:`receive`: complete frame headers checked (CRC,
        signature; valid or not). A datagram crafted so that a frame header
        starts every few bytes would otherwise cost one check per header
        (pymavlink's decoding of each took 0.15 s for one 64 KB datagram); past
        the budget the rest of the datagram is dropped
        (``rx_frame_budget_cuts``) and the next datagrams wait.
    max_frames_datagram : int
        The same for one datagram: the pymavlink-free work between two socket
        reads (each read releases the GIL, so this bounds how long the link's
        thread keeps the control chain's thread waiting).
    max_msgs : int
        Message budget per :meth:`receive`: frames that passed every check and
        are decoded and handed on (the expensive part: decoding, then the
        service's answers). No datagram is read once it is spent; more frames
        in the datagram that spent it are dropped (``rx_msg_budget_drops``).
    signer : Signer, optional
        MAVLink 2 signing (:mod:`.signing`): every frame sent is signed and
        every frame received checked; frames refused are counted and dropped.
    rate_limit : RateLimit, optional
        A source address sending faster than this has its datagrams dropped
        unread (``rx_rate_limited``, a few microseconds each), so a flood from
        one address neither costs parsing nor crowds the other stations out of
        the per-poll bound (they are not counted in ``rx_datagrams``, but in
        the ``max_datagrams`` bound).
    max_peers : int
        At most this many stations are sent to besides the endpoints (without
        signing anyone can be a peer: a bound on what we send); others heard
        are answered directly but not streamed to (``peers_refused``).
    """

    def __init__(self, bind: Address, endpoints: list[Address], sysid: int, compid: int = 1,
                 max_datagrams: int = 64, max_bytes: int = 65536,
                 peer_timeout_s: float = 10.0, max_frames: int = 128, max_msgs: int = 8,
                 signer: signing.Signer | None = None, rate_limit: RateLimit | None = None,
                 max_peers: int = 8, max_frames_datagram: int = 32):
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.max_datagrams = int(max_datagrams)
        self.max_bytes = int(max_bytes)
        self.max_frames = int(max_frames)
        self.max_msgs = int(max_msgs)
        self.max_frames_datagram = int(max_frames_datagram)
        self.rate_limit = rate_limit
        self.max_peers = int(max_peers)
        self._buckets: dict[Address, _Bucket] = {}
        self.peer_timeout_s = float(peer_timeout_s)
        self.endpoints: list[Address] = [(str(h), int(p)) for h, p in endpoints]
        self.peers: dict[Address, Peer] = {}
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        #: the encoder: MAVLink 2 frames from (sysid, compid), its own sequence
        self.mav = mavlink2.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self.signer = signer
        if signer is not None:
            signer.attach(self.mav)
        # a separate decoder without a key (decode() touches no sequence or buffer
        # state; signatures are checked by the signer, not by pymavlink)
        self._dec = mavlink2.MAVLink(None)
        self._budget = self.max_frames
        self._msg_budget = self.max_msgs
        self._buf = bytearray(_RECV_BUF)
        self._view = memoryview(self._buf)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setblocking(False)
            self.sock.bind((str(bind[0]), int(bind[1])))
        except OSError:
            self.sock.close()
            raise
        self._port = self.sock.getsockname()[1]
        self._dests: list[Address] = list(self.endpoints)

    @property
    def address(self) -> Address:
        """The bound local address (host, port)."""
        return self.sock.getsockname()[:2]

    # ------------------------------------------------------------------ receive
    def receive(self, t: float) -> list[tuple[mavlink2.MAVLink_message, Address]]:
        """Read at most the per-poll bound of datagrams; return the messages in them.

        Never blocks. Each message comes with the address it came from; the
        peer table is updated for every datagram that held a message passed on
        (with signing on: a correctly signed one).
        """
        out: list[tuple[mavlink2.MAVLink_message, Address]] = []
        st = self.stats
        if self.signer is not None:
            self.signer.clock(t)
        nbytes = 0
        limited = True
        self._budget = self.max_frames
        self._msg_budget = self.max_msgs
        for _ in range(self.max_datagrams):
            if nbytes >= self.max_bytes or self._budget <= 0 or self._msg_budget <= 0:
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
            if self.rate_limit is not None and not self._admit(addr, t):
                st["rx_rate_limited"] += 1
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

    def _admit(self, addr: Address, t: float) -> bool:
        """One token from ``addr``'s bucket at ``t``, if it has one."""
        rl = self.rate_limit
        bk = self._buckets
        b = bk.pop(addr, None)  # re-inserted last: the dict's order is least recent first
        if b is None:
            if len(bk) >= rl.max_sources:
                del bk[next(iter(bk))]  # the source heard longest ago
            b = _Bucket(rl.burst, t)
        else:
            # max(0): HAL time moves back on a simulator reset
            b.tokens = min(rl.burst, b.tokens + max(0.0, t - b.t) * rl.datagrams_per_s)
            b.t = t
        bk[addr] = b
        if b.tokens < 1.0:
            return False
        b.tokens -= 1.0
        return True

    def parse_datagram(self, data: bytes,
                       addr: Address = ("", 0)) -> list[mavlink2.MAVLink_message]:
        """The messages passed on from one datagram (counted like received ones,
        with a fresh frame budget; ``addr`` as if it came from there)."""
        out: list = []
        self._budget = self.max_frames
        self._msg_budget = self.max_msgs
        st = self.stats
        st["rx_datagrams"] += 1
        st["rx_bytes"] += len(data)
        if not data:
            st["rx_empty_datagrams"] += 1
        self._parse(bytes(data), addr, out)
        return [m for m, _ in out]

    def _parse(self, data: bytes, addr: Address, out: list) -> mavlink2.MAVLink_message | None:
        """Frame one datagram; append the messages passed on to ``out``; return the
        last one that is authentic (a peer's proof of life), or None.

        The checks that refuse a frame run before pymavlink decodes it, cheapest
        first (header, known id, CRC with the id's CRC_EXTRA, signature, system
        id): a refused frame costs a few microseconds, a decoded one tens."""
        st = self.stats
        i, n = 0, len(data)
        last = None
        nxt = _Markers(data)
        checks = 0
        while i < n:
            j = nxt.find(i)
            if j < 0:
                st["rx_junk_bytes"] += n - i
                break
            st["rx_junk_bytes"] += j - i
            i = j
            if data[i] == _V2:
                if n - i < 10:
                    st["rx_truncated"] += 1
                    st["rx_junk_bytes"] += n - i
                    break
                _, mlen, iflags, sysid, compid, lo, hi = _V2_HEADER.unpack_from(data, i)
                signed = bool(iflags & _SIGNED)
                hlen = 10
                msgid = lo | hi << 16
                flen = mlen + 12 + (13 if signed else 0)
            else:
                if n - i < 6:
                    st["rx_truncated"] += 1
                    st["rx_junk_bytes"] += n - i
                    break
                _, mlen, sysid, compid, msgid = _V1_HEADER.unpack_from(data, i)
                signed = False
                hlen = 6
                flen = mlen + 8
            if i + flen > n:
                st["rx_truncated"] += 1
                st["rx_junk_bytes"] += 1
                i += 1  # a marker byte inside junk: look for a real frame after it
                continue
            if self._budget <= 0 or checks >= self.max_frames_datagram:
                st["rx_frame_budget_cuts"] += 1
                st["rx_junk_bytes"] += n - i
                break
            self._budget -= 1
            checks += 1
            extra = _CRC_EXTRA.get(msgid)
            if extra is None:
                # no CRC_EXTRA for an unknown id: the frame cannot be verified, so
                # its length cannot be trusted either. Skipping it whole when a
                # marker or the datagram's end follows it (as this once did) let a
                # junk header swallow the valid frames after it (hypothesis found
                # one); its bytes are scanned like junk.
                st["rx_unknown_msgid"] += 1
                st["rx_junk_bytes"] += 1
                i += 1
                continue
            c = i + hlen + mlen
            if _crc16(extra, _crc16(data[i + 1:c], 0xFFFF)) != data[c] | data[c + 1] << 8:
                st["rx_bad_crc"] += 1
                st["rx_junk_bytes"] += 1
                i += 1
                continue
            frame = data[i:i + flen]
            i += flen
            st["rx_frames"] += 1
            st["rx_frame_bytes"] += flen
            ok_sig = self._accept(frame, msgid, signed, sysid, compid, addr)
            if ok_sig is None:
                continue
            if self._msg_budget <= 0:
                st["rx_msg_budget_drops"] += 1
                continue
            self._msg_budget -= 1
            try:
                msg = self._dec.decode(bytearray(frame))
            except Exception:  # a payload pymavlink cannot unpack (CRC was right)
                st["rx_undecodable"] += 1
                continue
            msg._signed = ok_sig
            if ok_sig:
                msg._link_id = frame[-signing.SIG_BLOCK]
            st["rx_msgs"] += 1
            out.append((msg, addr))
            if self.signer is None or ok_sig:
                last = msg
        return last

    def _accept(self, frame: bytes, msgid: int, signed: bool, sysid: int, compid: int,
                addr: Address) -> bool | None:
        """Signing and system-id checks of one CRC-valid frame: None refused (counted),
        else whether it is correctly signed."""
        st = self.stats
        ok = False
        if self.signer is not None:
            verdict = self.signer.check(frame, msgid, signed, sysid, compid)
            if verdict == signing.OK:
                ok = True
            elif verdict == signing.UNSIGNED_ALLOWED:
                st["rx_unsigned_allowed"] += 1
            else:
                st[_VERDICT_STAT[verdict]] += 1
                return None
        if sysid == self.sysid:
            # nothing else of our system is on the ground link: our own frames
            # come back only from our own port (an endpoint that is us)
            if compid == self.compid and addr[1] == self._port:
                st["rx_looped_back"] += 1
            else:
                st["rx_spoofed_sysid"] += 1
            return None
        return ok

    def _heard(self, addr: Address, t: float, sysid: int, compid: int) -> None:
        p = self.peers.get(addr)
        if p is None:
            if sysid == self.sysid:
                return  # our own system's id: never a ground station
            if len(self.peers) >= self.max_peers:
                self.stats["peers_refused"] += 1
                return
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
        sg = self.signer
        if sg is not None:
            sg.before_pack(mav)
        buf = msg.pack(mav)
        if sg is not None:
            sg.after_pack(mav)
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


class _Markers:
    """The next protocol marker at or after a position (each byte scanned once)."""

    __slots__ = ("data", "v1", "v2")

    def __init__(self, data: bytes):
        self.data = data
        self.v1 = data.find(_MARKERS[0])
        self.v2 = data.find(_MARKERS[1])

    def find(self, i: int) -> int:
        if 0 <= self.v1 < i:
            self.v1 = self.data.find(_MARKERS[0], i)
        if 0 <= self.v2 < i:
            self.v2 = self.data.find(_MARKERS[1], i)
        a, b = self.v2, self.v1
        if a < 0:
            return b
        if b < 0:
            return a
        return min(a, b)
