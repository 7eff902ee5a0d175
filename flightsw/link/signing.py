"""MAVLink 2 message signing on the vehicle: the key, the checks, the timestamp.

The MAVLink 2 signing specification (mavlink.io, "Message signing"): a
signed frame carries a 13-byte block after its CRC, ``link_id`` (1 byte), a
48-bit ``timestamp`` in units of 10 us since 1 January 2015 00:00 UTC, and
the first 6 bytes of ``sha256(secret_key + frame[:-6])``. A receiver keeps
the newest timestamp per stream ``(link_id, srcSystem, srcComponent)`` and
accepts a frame only when its signature is right and its timestamp is newer
than that stream's last one; a stream it has not seen may be at most
``new_stream_window_s`` (the spec's one minute) behind the receiver's own
timestamp. Its own timestamp only goes forward: the last one sent + 1, at
least the clock's, at least the newest accepted one.

Here the check is done by this module, not by pymavlink's
``MAVLink.check_signature``: that one stores a stream's timestamp *before* it
has checked the signature, so one forged frame with a timestamp far in the
future locks the real ground station's stream out (every later timestamp
looks old). Here only a frame whose signature is right moves a stream.

Time. flightsw never reads the wall clock: the vehicle's signing timestamp
is ``epoch_unix_s + (t - t0)`` at HAL time ``t`` (see :class:`Signer`), where
``epoch_unix_s`` is the wall-clock time of HAL time ``t0`` given by the
launcher's glue (``flightsw/link/runner.py`` reads it once at start-up), or,
without one, the signing epoch itself: a vehicle with no clock then starts
at 1 January 2015 and takes the ground station's time from its first
correctly signed frame (the spec's rule for systems without a real-time
clock); until then a ground station rejects the vehicle's frames as a stream
too old.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as M

from src_common.config import ConfigError, Section

#: seconds from 1 Jan 1970 to the MAVLink signing epoch, 1 Jan 2015 00:00 UTC
SIGNING_EPOCH_UNIX_S = 1420070400
KEY_BYTES = 32
SIG_BLOCK = M.MAVLINK_SIGNATURE_BLOCK_LEN  # 13: link id, 6-byte timestamp, 6-byte signature
_TS_MAX = (1 << 48) - 1

#: verdicts of :meth:`Signer.check`
OK, UNSIGNED_ALLOWED, UNSIGNED, BAD_SIGNATURE, REPLAYED, OLD_TIMESTAMP = (
    "ok", "unsigned_allowed", "unsigned", "bad_signature", "replayed", "old_timestamp")


class KeyFileError(ValueError):
    """A signing key file that cannot be used; the message names the file and why."""


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte secret key in ``path``: 64 hexadecimal characters (surrounding
    white space ignored), the format of ``python -m gcs_tools --signing-key``.

    Raises
    ------
    KeyFileError
        ``"FILE: why (expected 64 hexadecimal characters, a 32-byte key)"``.
    """
    expect = f"expected {2 * KEY_BYTES} hexadecimal characters, a {KEY_BYTES}-byte key"
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no such file ({expect})") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: {exc.strerror or exc} ({expect})") from None
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise KeyFileError(f"{path}: not a text file ({expect})") from None
    if len(text) != 2 * KEY_BYTES:
        raise KeyFileError(f"{path}: {len(text)} characters, {expect}")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(f"{path}: not hexadecimal (0-9, a-f; {expect})") from None


@dataclass(frozen=True)
class SigningConfig:
    """``link.signing`` of config/link.yaml, validated; ``key`` None: signing off."""

    key: bytes | None
    key_file: str | None
    link_id: int
    #: message ids accepted without a (valid) signature while signing is on
    allow_unsigned: frozenset[int]
    #: a stream first heard may be this far behind our timestamp
    new_stream_window_s: float

    @property
    def enabled(self) -> bool:
        return self.key is not None


SIGNING_KEYS = ("key_file", "link_id", "allow_unsigned", "new_stream_window_s")
#: the only messages ``allow_unsigned`` may name (they command nothing)
UNSIGNED_ALLOWABLE = ("HEARTBEAT", "RADIO_STATUS")


def parse_signing(sec: Section, base_dir: Path | None, key_file: str | Path | None = None,
                  key_key: str = "link.signing.key_file") -> SigningConfig:
    """Validate ``link.signing`` (``sec``); read the key file.

    ``key_file`` given (the launcher's ``--signing-key``) replaces the
    config's ``key_file`` and is taken as it is; the config's is relative to
    ``base_dir`` (the config file's folder) unless absolute. Errors name the
    file and the key.
    """
    sec.only(SIGNING_KEYS)
    if "key_file" not in sec.data:
        raise ConfigError(sec.path, key_key, "missing (null: signing off)")
    link_id = sec.int("link_id", min=0)
    if link_id > 255:
        raise ConfigError(sec.path, sec._key("link_id"), f"must be 0..255, got {link_id}")
    names = sec._get("allow_unsigned", None)
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ConfigError(sec.path, sec._key("allow_unsigned"),
                          f"expected a list of message names, got {names!r}")
    allow = set()
    for n in names:
        mid = getattr(M, f"MAVLINK_MSG_ID_{n}", None)
        if mid is None:
            raise ConfigError(sec.path, sec._key("allow_unsigned"),
                              f"{n!r} is not a MAVLink message name")
        if n not in UNSIGNED_ALLOWABLE:
            raise ConfigError(sec.path, sec._key("allow_unsigned"),
                              f"{n}: only {' and '.join(UNSIGNED_ALLOWABLE)} may be accepted "
                              "unsigned (anything else would let an unsigned station act)")
        allow.add(int(mid))
    window = sec.float("new_stream_window_s", positive=True)
    path: Path | None = None
    if key_file is not None:
        path = Path(key_file)
    else:
        raw = sec._get("key_file", None)
        if raw is not None:
            if not isinstance(raw, str) or not raw:
                raise ConfigError(sec.path, key_key, f"expected a file name or null, got {raw!r}")
            path = Path(raw).expanduser()
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
    key = None
    if path is not None:
        try:
            key = read_key_file(path)
        except KeyFileError as exc:
            if key_file is not None:
                raise
            raise ConfigError(sec.path, key_key, str(exc)) from None
    return SigningConfig(key=key, key_file=None if path is None else str(path),
                         link_id=link_id, allow_unsigned=frozenset(allow),
                         new_stream_window_s=window)


def signing_off() -> SigningConfig:
    """Signing disabled (a link config without a ``signing`` section)."""
    return SigningConfig(None, None, 0, frozenset(), 0.0)


def timestamp_of(unix_s: float) -> int:
    """The signing timestamp (10 us since 1 Jan 2015) of a wall-clock time."""
    return max(0, min(_TS_MAX, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000)))


def frame_signature(key: bytes, frame_without_sig: bytes | bytearray | memoryview) -> bytes:
    """The spec's 6-byte signature of a frame (everything before the signature)."""
    return hashlib.sha256(key + bytes(frame_without_sig)).digest()[:6]


class Signer:
    """Signs outgoing frames and checks incoming ones (one per link).

    Parameters
    ----------
    cfg : SigningConfig
        Must be enabled.
    t0 : float
        HAL time at which the wall clock read ``epoch_unix_s``.
    epoch_unix_s : float, optional
        Wall-clock seconds at ``t0`` (from the launcher's glue); None: the
        signing epoch (a vehicle without a clock, see the module docstring).

    ``stream_timestamps`` holds the newest accepted timestamp per
    ``(link_id, sysid, compid)``; only correctly signed frames create or move
    an entry, so its size is bounded by the authentic streams.
    """

    def __init__(self, cfg: SigningConfig, t0: float = 0.0, epoch_unix_s: float | None = None):
        if cfg.key is None:
            raise ValueError("Signer needs a key (signing is off)")
        self.cfg = cfg
        self.key = cfg.key
        self.t0 = float(t0)
        self._base = timestamp_of(SIGNING_EPOCH_UNIX_S if epoch_unix_s is None
                                  else float(epoch_unix_s))
        #: the next outgoing timestamp is at least this (10 us units)
        self.timestamp = self._base
        self.window = int(cfg.new_stream_window_s * 100_000)
        self.stream_timestamps: dict[tuple[int, int, int], int] = {}

    def clock(self, t: float) -> None:
        """Our timestamp at HAL time ``t`` (it never goes back)."""
        ts = self._base + int((float(t) - self.t0) * 100_000)
        if ts > self.timestamp:
            self.timestamp = min(ts, _TS_MAX)

    def rebase(self, t: float, unix_s: float) -> None:
        """From now on HAL time ``t`` is wall-clock ``unix_s`` (the glue's, in
        lockstep: simulated time runs faster than the stations' clocks, and a
        clock that runs ahead of theirs soon refuses every new station as more
        than ``new_stream_window_s`` old). Our timestamp still never goes back."""
        self.t0 = float(t)
        self._base = timestamp_of(float(unix_s))

    def attach(self, mav: M.MAVLink) -> None:
        """Make pymavlink's encoder ``mav`` sign every frame it packs with our key,
        link id and timestamp (:meth:`before_pack` keeps the timestamp ours)."""
        s = mav.signing
        s.secret_key = self.key
        s.link_id = self.cfg.link_id
        s.sign_outgoing = True
        s.timestamp = self.timestamp

    def before_pack(self, mav: M.MAVLink) -> None:
        """Called before each pack: the frame gets ``max(ours, last sent + 1)``."""
        s = mav.signing
        if s.timestamp < self.timestamp:
            s.timestamp = self.timestamp

    def after_pack(self, mav: M.MAVLink) -> None:
        # pymavlink advanced its timestamp by one for the frame it signed
        self.timestamp = max(self.timestamp, mav.signing.timestamp)

    def check(self, frame: bytes | memoryview, msg_id: int, signed: bool, sysid: int,
              compid: int) -> str:
        """The verdict on one CRC-valid frame (``frame``: all of it, signature included).

        Returns one of :data:`OK`, :data:`UNSIGNED_ALLOWED` (unsigned, or
        MAVLink 1, of a message ``allow_unsigned`` names), :data:`UNSIGNED`,
        :data:`BAD_SIGNATURE`, :data:`REPLAYED` (not newer than the stream's
        last), :data:`OLD_TIMESTAMP` (a new stream too far behind ours).
        """
        if not signed:
            return UNSIGNED_ALLOWED if msg_id in self.cfg.allow_unsigned else UNSIGNED
        link_id = frame[-SIG_BLOCK]
        ts = int.from_bytes(bytes(frame[-12:-6]), "little")
        if not hmac.compare_digest(frame_signature(self.key, frame[:-6]), bytes(frame[-6:])):
            return BAD_SIGNATURE
        key = (link_id, sysid, compid)
        last = self.stream_timestamps.get(key)
        if last is not None:
            if ts <= last:
                return REPLAYED
        elif ts + self.window < self.timestamp:
            return OLD_TIMESTAMP
        self.stream_timestamps[key] = ts
        if ts > self.timestamp:
            self.timestamp = ts  # the spec: our timestamp is at least the newest accepted
        return OK
