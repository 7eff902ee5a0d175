"""The ground station's end of a MAVLink 2 link over UDP.

One UDP socket, and each datagram parsed on its own by a fresh
``MAVLink`` parser: pymavlink's ``mavutil`` treats UDP as a byte stream, so a
truncated frame at the end of one datagram would swallow the valid frames of
the next. The parsers share one signing state, so MAVLink 2 signing (replay
timestamps per stream) works across datagrams.

Addresses (``--connect``):

``udpin:HOST:PORT``
    listen on HOST:PORT; the vehicle sends there (PX4's SITL convention: it
    sends to 127.0.0.1:14550 for QGroundControl and 127.0.0.1:14540 for API
    clients). We answer the address the vehicle's datagrams come from.
``udpout:HOST:PORT``
    send to the vehicle at HOST:PORT from an ephemeral port; the vehicle
    answers the address it hears us from. Our heartbeat (1 Hz, sent at once)
    introduces us.

This is ground code: it uses the wall clock (tlog timestamps, signing) and a
monotonic clock (timeouts).
"""

from __future__ import annotations

import os
import select
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

DEFAULT_CONNECT = "udpin:0.0.0.0:14540"
GCS_COMPONENT = mavlink2.MAV_COMP_ID_MISSIONPLANNER
HEARTBEAT_PERIOD_S = 1.0
#: seconds between 1 Jan 1970 and the MAVLink signing epoch (1 Jan 2015)
SIGNING_EPOCH_S = 1420070400
SIGNING_KEY_BYTES = 32


class LinkError(Exception):
    """The link could not be opened or the vehicle did not answer (one line)."""


class UsageError(Exception):
    """A bad argument or file (one line naming it)."""


@dataclass(frozen=True)
class Address:
    """A parsed ``--connect`` address."""

    mode: str  # "udpin" or "udpout"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_address(text: str) -> Address:
    """Parse ``udpin:HOST:PORT`` or ``udpout:HOST:PORT`` (``udp:`` is ``udpin:``).

    Raises
    ------
    UsageError
        naming ``--connect`` and what was given.
    """
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "udp") or not parts[1]:
        raise UsageError(f"--connect: expected udpin:HOST:PORT or udpout:HOST:PORT, got {text!r}")
    try:
        port = int(parts[2])
    except ValueError:
        raise UsageError(f"--connect: port {parts[2]!r} is not a number (in {text!r})") from None
    if not 0 <= port <= 65535 or (parts[0] == "udpout" and port == 0):
        raise UsageError(f"--connect: port {port} is out of range (in {text!r})")
    mode = "udpin" if parts[0] == "udp" else parts[0]
    return Address(mode, parts[1], port)


def load_signing_key(path: str) -> bytes:
    """Read a MAVLink 2 signing key: 64 hexadecimal characters (32 bytes) in a text file.

    Raises
    ------
    UsageError
        naming ``--signing-key`` and the file, for a missing file or a bad key.
    """
    try:
        with open(path, encoding="ascii", errors="strict") as f:
            text = f.read().strip()
    except FileNotFoundError:
        raise UsageError(f"--signing-key: {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not a text file"
        raise UsageError(f"--signing-key: {path}: {reason}") from None
    if len(text) != 2 * SIGNING_KEY_BYTES:
        raise UsageError(f"--signing-key: {path}: expected {2 * SIGNING_KEY_BYTES} hexadecimal "
                         f"characters (a {SIGNING_KEY_BYTES}-byte key), found {len(text)}")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise UsageError(f"--signing-key: {path}: not hexadecimal (expected "
                         f"{2 * SIGNING_KEY_BYTES} characters 0-9, a-f)") from None


def signing_timestamp(wall_s: float) -> int:
    """MAVLink signing timestamp (10 us units since 1 Jan 2015) of a wall-clock time."""
    return int((wall_s - SIGNING_EPOCH_S) * 100_000)


def enum_name(enum: str, value: int) -> str:
    """Name of a MAVLink enum value (``MAV_RESULT`` 2 -> ``MAV_RESULT_DENIED``), or the number."""
    entry = mavlink2.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum}({int(value)})"


class _Writer:
    def __init__(self, link: Link):
        self.link = link

    def write(self, buf: bytes) -> None:
        self.link._send_bytes(bytes(buf))


class Link:
    """A MAVLink 2 link to one vehicle over UDP.

    Parameters
    ----------
    address
        where to listen (``udpin``) or send (``udpout``).
    sysid, compid
        our system and component id (a GCS: 255, MAV_COMP_ID_MISSIONPLANNER).
    signing_key
        32-byte MAVLink 2 signing key: outgoing messages are signed, incoming
        unsigned or badly signed ones dropped (and counted).
    recorder
        called with ``(wall_time_s, raw_message_bytes)`` for every message sent
        and every message received (the tlog writer).
    """

    def __init__(self, address: Address, sysid: int = 255, compid: int = GCS_COMPONENT,
                 signing_key: bytes | None = None,
                 recorder: Callable[[float, bytes], None] | None = None):
        self.address = address
        self.sysid = sysid
        self.compid = compid
        self.recorder = recorder
        self.peer: tuple[str, int] | None = None
        self.target_system: int | None = None
        self.target_component: int | None = None
        self.rejected = 0  # frames dropped: bad CRC, bad or missing signature
        self.received = 0
        self.listeners: list[Callable[[mavlink2.MAVLink_message], None]] = []
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if address.mode == "udpin":
                self._sock.bind((address.host, address.port))
            else:
                self.peer = (socket.gethostbyname(address.host), address.port)
                self._sock.bind(("0.0.0.0", 0))
        except OSError as exc:
            self._sock.close()
            hint = ""
            if exc.errno in (98, 48, 10048):  # EADDRINUSE on Linux, macOS, Windows
                hint = (" (another ground station listens there: QGroundControl uses 14550, "
                        "MAVSDK 14540; choose another with --connect)")
            raise LinkError(f"cannot open {address}: {exc.strerror or exc}{hint}") from None
        self._sock.setblocking(False)
        self.signing = mavlink2.MAVLinkSigning()
        if signing_key is not None:
            self.signing.secret_key = signing_key
            self.signing.sign_outgoing = True
            self.signing.link_id = 0
            self.signing.timestamp = signing_timestamp(time.time())
            self.signing.allow_unsigned_callback = (
                lambda _mav, msg_id: msg_id == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS)
        self.mav = mavlink2.MAVLink(_Writer(self), srcSystem=sysid, srcComponent=compid)
        self.mav.signing = self.signing
        self._pending: deque[mavlink2.MAVLink_message] = deque()
        self._next_heartbeat = 0.0
        self.heartbeat()

    # ------------------------------------------------------------------ plumbing
    @property
    def local_port(self) -> int:
        """The port our socket is bound to (the ephemeral one for ``udpout``)."""
        return self._sock.getsockname()[1]

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _send_bytes(self, buf: bytes) -> None:
        if self.recorder is not None:
            self.recorder(time.time(), buf)
        if self.peer is None:
            return  # udpin before the vehicle was heard: nobody to send to yet
        try:
            self._sock.sendto(buf, self.peer)
        except OSError:
            pass  # an unreachable peer (ICMP) must not end the tool; timeouts report it

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        """Send one message to the vehicle."""
        self.mav.send(msg)

    def heartbeat(self) -> None:
        """Send our GCS heartbeat now (also sent every second while receiving)."""
        self.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                            0, 0, mavlink2.MAV_STATE_ACTIVE))
        self._next_heartbeat = time.monotonic() + HEARTBEAT_PERIOD_S

    def parse_datagram(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        """Messages in one datagram, parsed on their own (bad frames dropped and counted)."""
        parser = mavlink2.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        parser.signing = self.signing
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except mavlink2.MAVError:
            self.rejected += 1
            return []
        good = []
        for m in msgs:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                self.rejected += 1
            else:
                good.append(m)
        return good

    def receive(self, timeout: float) -> list[mavlink2.MAVLink_message]:
        """Messages that arrive within ``timeout`` seconds (returns at the first datagram)."""
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self.heartbeat()
        wait = max(0.0, min(timeout, self._next_heartbeat - now))
        ready, _, _ = select.select([self._sock], [], [], wait)
        if not ready:
            return []
        out = []
        while True:
            try:
                data, sender = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # e.g. ICMP port unreachable reported on the next recv (udpout)
            msgs = self.parse_datagram(data)
            for m in msgs:
                self.received += 1
                if self.recorder is not None:
                    self.recorder(time.time(), bytes(m.get_msgbuf()))
                if (self.address.mode == "udpin" and
                        (self.target_system is None or m.get_srcSystem() == self.target_system)):
                    self.peer = sender
                for listener in self.listeners:
                    listener(m)
            out.extend(msgs)
        return out

    def wait(self, match: Callable[[mavlink2.MAVLink_message], bool], timeout: float,
             types: tuple[str, ...] = ()) -> mavlink2.MAVLink_message | None:
        """The first message from the target (any system before one is chosen) of one of
        ``types`` (all if empty) for which ``match`` is true, or None after ``timeout`` s.

        Messages received are consumed in order: those before the match are
        dropped, those after it wait for the next call."""
        deadline = time.monotonic() + timeout
        while True:
            while self._pending:
                m = self._pending.popleft()
                if types and m.get_type() not in types:
                    continue
                if self.target_system is not None and m.get_srcSystem() != self.target_system:
                    continue
                if match(m):
                    return m
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._pending.extend(self.receive(left))

    def pump(self, duration: float) -> None:
        """Receive (feeding the listeners) for ``duration`` seconds; what arrives is
        not kept for :meth:`wait`."""
        self._pending.clear()
        deadline = time.monotonic() + duration
        while (left := deadline - time.monotonic()) > 0:
            self.receive(left)

    # ------------------------------------------------------------------ vehicle
    def connect(self, timeout: float, target: int | None = None) -> mavlink2.MAVLink_message:
        """Wait for an autopilot's HEARTBEAT and make it the target.

        The first autopilot heard (not a GCS, autopilot not INVALID), or the system
        ``target``; component 1 is preferred when several components beat.

        Raises
        ------
        LinkError
            "no heartbeat from a vehicle on ADDR within S s" (with the count of
            rejected frames when signing dropped some).
        """
        def is_vehicle(m: mavlink2.MAVLink_message) -> bool:
            return (m.type != mavlink2.MAV_TYPE_GCS
                    and m.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
                    and (target is None or m.get_srcSystem() == target)
                    and m.get_srcSystem() != self.sysid)

        hb = self.wait(is_vehicle, timeout, ("HEARTBEAT",))
        if hb is None:
            who = "a vehicle" if target is None else f"vehicle {target}"
            extra = ""
            if self.signing.secret_key is not None and not self.received and not self.rejected:
                extra = " (nothing heard: a signing vehicle ignores a wrong key; check " \
                        "--signing-key)"
            elif self.rejected:
                extra = (f" ({self.rejected} frames dropped: bad CRC or signature; "
                         "check --signing-key)" if self.signing.secret_key is not None
                         else f" ({self.rejected} bad frames dropped)")
            raise LinkError(f"no heartbeat from {who} on {self.address} within "
                            f"{timeout:g} s{extra}")
        self.target_system = hb.get_srcSystem()
        self.target_component = hb.get_srcComponent()
        if self.target_component != mavlink2.MAV_COMP_ID_AUTOPILOT1:
            # another component beat first; take the autopilot if it beats too (briefly)
            hb1 = self.wait(lambda m: (m.get_srcComponent() == mavlink2.MAV_COMP_ID_AUTOPILOT1
                                       and is_vehicle(m)), min(1.5, timeout), ("HEARTBEAT",))
            if hb1 is not None:
                self.target_component = mavlink2.MAV_COMP_ID_AUTOPILOT1
                hb = hb1
        return hb

    def request_message(self, msg_id: int, *params: float) -> None:
        """Send MAV_CMD_REQUEST_MESSAGE for ``msg_id`` (no wait for the ack)."""
        p = list(params) + [0.0] * (6 - len(params))
        self.send(self.mav.command_long_encode(self.target_system or 0, self.target_component or 0,
                                               mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                                               float(msg_id), *p[:6]))


def env_connect() -> str:
    """The default ``--connect``: ``$GCS_CONNECT`` if set, else :data:`DEFAULT_CONNECT`."""
    return os.environ.get("GCS_CONNECT", DEFAULT_CONNECT)
