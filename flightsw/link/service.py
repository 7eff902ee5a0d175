"""The ground link as one object the executive polls: :class:`LinkService`.

``poll(t)`` does, in order and without ever blocking: receive (bounded,
:mod:`.transport`), dispatch every message (heartbeats of ground stations
to the peer table and the link-loss time, then the mission service, the
parameter service, the commands), answer completed vehicle requests, send
the vehicle's new events as STATUSTEXT, take the newest per-tick record and
send the streams that are due. Everything is a function of the ``t``
sequence it is called with (and of what arrives), so it can run inline in a
lockstep simulation; it may also run in its own thread (the port is
thread-safe; ``poll`` and ``close`` take a lock of their own).

The mission and parameter services (``flightsw.link.mission``,
``flightsw.link.params``) are optional: when their modules are missing the
link runs without them (counted as ``services_missing``).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flightsw.commander import InAirConfig, load_commander_config
from flightsw.link.commands import CommandHandler, Origin
from flightsw.link.port import VehiclePort
from flightsw.link.signing import Signer, SigningConfig, parse_signing, signing_off
from flightsw.link.streams import STREAM_NAMES, StreamContext, Streams, servo_ranges
from flightsw.link.transport import REJECT_KEYS, RateLimit, UdpTransport
from flightsw.record import RECORD_DTYPE
from src_common.config import ConfigError, Section, config_dir, load_airframe, load_yaml
from src_common.geo import GeoOrigin

M = mavlink2
CAP_BASE = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
PARAM_ENCODING_CAPS = {"bytewise": M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                       "c_cast": M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST}
STATUSTEXT_LEN = 50
#: NAMED_VALUE_INT rows sent with ``HEALTH`` (the NAMED_VALUE_INT stream): the
#: link's input counters by name (at most 10 characters), each the sum of
#: these :meth:`LinkService.stats` keys
COUNTER_ROWS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("LNK_RX_MSG", ("rx_msgs",)),
    ("LNK_BADCRC", ("rx_bad_crc",)),
    ("LNK_TRUNC", ("rx_truncated",)),
    ("LNK_JUNK_B", ("rx_junk_bytes",)),
    ("LNK_UNKNWN", ("rx_unknown_msgid",)),
    ("LNK_UNSIGN", ("rx_unsigned",)),
    ("LNK_BADSIG", ("rx_bad_signature",)),
    ("LNK_REPLAY", ("rx_replayed", "rx_old_timestamp")),
    ("LNK_SPOOF", ("rx_spoofed_sysid",)),
    ("LNK_LIMIT", ("rx_limited_polls", "rx_frame_budget_cuts", "rx_msg_budget_drops")),
    ("LNK_RATE", ("rx_rate_limited",)),
    ("LNK_CMD_NO", ("cmd_denied", "cmd_unsupported")),
    ("LNK_SVCERR", ("service_errors",)),
)


@dataclass(frozen=True)
class Endpoint:
    name: str
    host: str
    port: int


@dataclass(frozen=True)
class LinkConfig:
    """``config/link.yaml`` ``link:`` section, validated."""

    source: str
    system_id: int
    component_id: int
    bind_host: str
    bind_port: int
    endpoints: tuple[Endpoint, ...]
    peer_timeout_s: float
    max_datagrams_per_poll: int
    max_bytes_per_poll: int
    ticket_timeout_s: float
    statustext_per_poll: int
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    version: tuple[int, int, int]
    uid: int
    param_encoding: str
    stream_rates_hz: dict[str, float] = field(default_factory=dict)
    max_stream_rate_hz: float = 50.0
    airframe: str = "default"
    #: the ``mission:`` section as written (the mission service validates it)
    mission: dict = field(default_factory=dict)
    #: frames checked per poll (valid or not) and messages passed on per poll
    #: (transport.UdpTransport's max_frames, max_msgs)
    max_frames_per_poll: int = 128
    max_msgs_per_poll: int = 8
    #: frames checked per datagram (transport.UdpTransport's max_frames_datagram)
    max_frames_per_datagram: int = 32
    #: per source address (transport.RateLimit); None: no limit
    rate_limit: RateLimit | None = None
    #: stations streamed to besides the endpoints
    max_peers: int = 8
    #: MAVLink 2 signing (``signing:``; off without a key)
    signing: SigningConfig = field(default_factory=signing_off)


_KEYS = ("system_id", "component_id", "bind", "endpoints", "peer_timeout_s",
         "max_datagrams_per_poll", "max_bytes_per_poll", "ticket_timeout_s",
         "statustext_per_poll", "home", "version", "uid", "param_encoding", "streams",
         "max_stream_rate_hz", "airframe", "mission", "max_frames_per_poll", "max_msgs_per_poll",
         "signing", "rate_limit", "max_peers",
         "max_frames_per_datagram")


def _port(sec: Section, key: str, allow_zero: bool) -> int:
    p = sec.int(key, min=0 if allow_zero else 1)
    if p > 65535:
        raise ConfigError(sec.path, sec._key(key), f"must be <= 65535, got {p}")
    return p


def parse_link_config(data: dict[str, Any], path: str | Path = "<dict>",
                      signing_key: str | Path | None = None) -> LinkConfig:
    """Validate a link config mapping (the whole file's mapping).

    ``signing_key`` (a key file, the launcher's ``--signing-key``) replaces
    ``link.signing.key_file``; a relative ``key_file`` in the config is taken
    from the config file's folder. A key file that cannot be used raises
    :class:`~flightsw.link.signing.KeyFileError` for ``signing_key``, else a
    ConfigError naming the config file, the key and the key file.
    """
    sec = Section(data, path).section("link")
    sec.only(_KEYS)
    sysid = sec.int("system_id", min=1)
    if sysid > 255:
        raise ConfigError(path, "link.system_id", f"must be 1..255, got {sysid}")
    compid = sec.int("component_id", min=1)
    if compid != 1:
        raise ConfigError(path, "link.component_id", f"must be 1 (the autopilot), got {compid}")
    b = sec.section("bind")
    b.only(("host", "port"))
    eps_raw = sec._get("endpoints", None)
    if not isinstance(eps_raw, list):
        raise ConfigError(path, "link.endpoints", "expected a list of {name, host, port}")
    eps = []
    for i, e in enumerate(eps_raw):
        if not isinstance(e, dict):
            raise ConfigError(path, f"link.endpoints[{i}]", "expected a mapping {name, host, port}")
        es = Section(e, path, f"link.endpoints[{i}]")
        es.only(("name", "host", "port"))
        eps.append(Endpoint(es.str("name"), es.str("host"), _port(es, "port", False)))
    home = sec.section("home")
    home.only(("lat_deg", "lon_deg", "alt_m"))
    ver = sec._get("version", None)
    if (not isinstance(ver, list) or len(ver) != 3
            or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255
                       for v in ver)):
        raise ConfigError(path, "link.version",
                          f"expected [major, minor, patch] 0..255, got {ver!r}")
    st = sec.section("streams")
    st.only(STREAM_NAMES)
    rates = {n: st.float(n, 0.0, min=0.0) for n in STREAM_NAMES}
    max_rate = sec.float("max_stream_rate_hz", positive=True)
    for n, hz in rates.items():
        if hz > max_rate:
            raise ConfigError(path, f"link.streams.{n}", f"must be <= max_stream_rate_hz "
                              f"({max_rate:g}), got {hz:g}")
    return LinkConfig(
        source=str(path), system_id=sysid, component_id=compid,
        bind_host=b.str("host"), bind_port=_port(b, "port", True), endpoints=tuple(eps),
        peer_timeout_s=sec.float("peer_timeout_s", positive=True),
        max_datagrams_per_poll=sec.int("max_datagrams_per_poll", min=1),
        max_bytes_per_poll=sec.int("max_bytes_per_poll", min=1),
        ticket_timeout_s=sec.float("ticket_timeout_s", positive=True),
        statustext_per_poll=sec.int("statustext_per_poll", min=1),
        home_lat_deg=home.float("lat_deg", min=-90.0, max=90.0),
        home_lon_deg=home.float("lon_deg", min=-180.0, max=180.0),
        home_alt_m=home.float("alt_m", min=-500.0, max=9000.0),
        version=(ver[0], ver[1], ver[2]), uid=sec.int("uid", min=0),
        param_encoding=sec.str("param_encoding", choices=tuple(PARAM_ENCODING_CAPS)),
        stream_rates_hz=rates, max_stream_rate_hz=max_rate,
        airframe=sec.str("airframe", "default"),
        mission=sec.section("mission", required=False).data,
        max_frames_per_poll=sec.int("max_frames_per_poll", min=1),
        max_msgs_per_poll=sec.int("max_msgs_per_poll", min=1),
        max_frames_per_datagram=sec.int("max_frames_per_datagram", min=1),
        rate_limit=_rate_limit(sec.section("rate_limit")),
        max_peers=sec.int("max_peers", min=1),
        signing=_signing(sec, path, signing_key),
    )


def _rate_limit(sec: Section) -> RateLimit:
    sec.only(("datagrams_per_s", "burst", "max_sources"))
    return RateLimit(datagrams_per_s=sec.float("datagrams_per_s", positive=True),
                     burst=sec.float("burst", min=1.0), max_sources=sec.int("max_sources", min=1))


def _signing(sec: Section, path: str | Path, key: str | Path | None) -> SigningConfig:
    base = Path(path).parent if str(path) != "<dict>" else None
    if not sec.has("signing"):
        if key is None:
            return signing_off()
        raise ConfigError(path, "link.signing", "missing section (needed with a signing key)")
    return parse_signing(sec.section("signing"), base, key)


def default_link_config() -> Path:
    return config_dir() / "link.yaml"


def load_link_config(path: str | Path | None = None,
                     signing_key: str | Path | None = None) -> LinkConfig:
    """Load ``config/link.yaml`` (or ``path``); ``signing_key`` as in
    :func:`parse_link_config`."""
    p = default_link_config() if path is None else Path(path)
    return parse_link_config(load_yaml(p), p, signing_key)


def _optional_services():
    """The mission and parameter service modules, or None each when not there (yet)."""
    try:
        from flightsw.link import mission
    except ImportError:
        mission = None
    try:
        from flightsw.link import params
    except ImportError:
        params = None
    return mission, params


def _item_to_leg(mission_service: Any):
    """Mission item -> leg (None: no leg) from the mission service's ``leg_of_seq``."""
    f = getattr(mission_service, "leg_of_seq", None)
    if f is None:
        return None

    def item_to_leg(seq: int) -> int | None:
        leg = f(seq)
        return None if leg is None or leg < 0 else int(leg)

    return item_to_leg


def _home(cfg: LinkConfig):
    try:
        from src_common.mission_items import Home
    except ImportError:
        return GeoOrigin(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m)
    return Home(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m)


class LinkService:
    """The vehicle's ground link.

    Parameters
    ----------
    port : VehiclePort
    cfg : LinkConfig, optional
        Default: :func:`load_link_config`.
    t0 : float
        HAL time of the vehicle's start (time_boot_ms counts from it).
    in_air : InAirConfig, optional
        The commander's in-air rule (EXTENDED_SYS_STATE); default from
        config/vehicle.yaml.
    airframe : Airframe, optional
        Surface limits for SERVO_OUTPUT_RAW; default ``cfg.airframe``.
    services : bool
        Load the mission and parameter services when they exist.
    params_config : path, optional
        Passed to the parameter service (``cfg_path``).
    signing_epoch_unix_s : float, optional
        With signing on: the wall-clock time (Unix seconds) at HAL time
        ``t0``, read once by the launcher's glue (the link never reads the
        wall clock); the signing timestamp is this plus HAL time since
        ``t0``. None: the signing epoch (:mod:`flightsw.link.signing`).
    """

    def __init__(self, port: VehiclePort, cfg: LinkConfig | None = None, t0: float = 0.0, *,
                 in_air: InAirConfig | None = None, airframe: Any = None,
                 services: bool = True, params_config: str | Path | None = None,
                 signing_epoch_unix_s: float | None = None):
        self.cfg = cfg = load_link_config() if cfg is None else cfg
        self.port = port
        self.t0 = float(t0)
        self._lock = threading.Lock()
        self.stats_local = dict.fromkeys(
            ("polls", "dispatched", "ignored_target", "unhandled", "gcs_heartbeats",
             "statustext", "events_deferred", "services_missing", "service_errors",
             "unsigned_heartbeats"), 0)
        self.last_gcs_heartbeat_t = -math.inf
        self.geo = GeoOrigin(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m)
        self.signer = (Signer(cfg.signing, self.t0, signing_epoch_unix_s)
                       if cfg.signing.enabled else None)
        self.transport = UdpTransport(
            (cfg.bind_host, cfg.bind_port), [(e.host, e.port) for e in cfg.endpoints],
            cfg.system_id, cfg.component_id, cfg.max_datagrams_per_poll,
            cfg.max_bytes_per_poll, cfg.peer_timeout_s, cfg.max_frames_per_poll,
            cfg.max_msgs_per_poll, self.signer, cfg.rate_limit, cfg.max_peers,
            cfg.max_frames_per_datagram)
        self.mav = self.transport.mav
        try:
            ia = in_air if in_air is not None else load_commander_config().in_air
            af = airframe if airframe is not None else load_airframe(cfg.airframe)
            a = af.actuators
            self.mission = self.params = None
            ms_mod, ps_mod = _optional_services() if services else (None, None)
            if services and ms_mod is None:
                self.stats_local["services_missing"] += 1
            if services and ps_mod is None:
                self.stats_local["services_missing"] += 1
            enc = cfg.param_encoding
            if ps_mod is not None:
                table = (None if params_config is None
                         else ps_mod.load_param_table(params_config))
                self.params = ps_mod.ParamService(port, self.send, table,
                                                  on_link_param=self._on_link_param,
                                                  timeout_s=cfg.ticket_timeout_s)
                enc = getattr(ps_mod, "ENCODING", None) or enc
            caps = CAP_BASE | PARAM_ENCODING_CAPS.get(enc, 0)
            self.ctx = StreamContext(
                home=self.geo, in_air=ia, t0=self.t0, capabilities=caps, version=cfg.version,
                uid=cfg.uid, link_quality=self._link_quality,
                servos=servo_ranges(a.rudder_limit_rad, a.elevon_limit_rad, a.flap_min_rad,
                                    a.flap_max_rad))
            self.streams = Streams(self.mav, self.ctx, cfg.stream_rates_hz, cfg.max_stream_rate_hz)
            if ms_mod is not None:
                mcfg = ms_mod.MissionConfig.from_section(
                    Section(cfg.mission, cfg.source, "link.mission"))
                self.mission = ms_mod.MissionService(port, self.send, _home(cfg), mcfg)
            self.commands = CommandHandler(
                port, self.streams, self.send, self.statustext, cfg.home_alt_m,
                cfg.ticket_timeout_s, _item_to_leg(self.mission))
        except BaseException:
            self.transport.close()
            raise
        self._rec = np.zeros((), dtype=RECORD_DTYPE)
        self._rec_seq = 0
        self._ev_seq = 0
        self._ev_backlog: list[tuple[int, str]] = []
        self._st_id = 0
        self._closed = False
        #: the last exception a mission/parameter service raised ("" none)
        self.last_service_error = ""

    @property
    def address(self) -> tuple[str, int]:
        """The bound UDP address."""
        return self.transport.address

    # ------------------------------------------------------------ sending
    def send(self, msg: M.MAVLink_message, to: Any = None) -> None:
        """Send one message: ``to`` None = every station; an address or an
        :class:`~flightsw.link.commands.Origin` = that station only."""
        if isinstance(to, Origin):
            to = to.address
        self.transport.send(msg, to)

    def statustext(self, severity: int, text: str, to: Any = None) -> None:
        """STATUSTEXT, in 50-byte chunks (MAVLink 2 ``id``/``chunk_seq``) when longer."""
        raw = text.encode("utf-8", "replace")
        self.stats_local["statustext"] += 1
        if len(raw) < STATUSTEXT_LEN:
            self.send(self.mav.statustext_encode(severity, raw, 0, 0), to)
            return
        self._st_id = self._st_id % 0xFFFF + 1
        chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # the end of a text that fills its last chunk
        for k, c in enumerate(chunks[:256]):
            self.send(self.mav.statustext_encode(severity, c, self._st_id, k), to)

    def _on_link_param(self, name: str, value: float) -> str:
        """The parameter service's ``apply: link`` rows: stream rates
        (``key: link.yaml:link.streams.NAME``). "" when applied, else why not."""
        row = next((r for r in getattr(self.params, "rows", ()) if r.get("name") == name), None)
        key = str(row.get("key", "")) if row else ""
        prefix = "link.yaml:link.streams."
        if not key.startswith(prefix):
            return f"{name}: not a parameter of the link"
        return self.streams.set_rate(key[len(prefix):], float(value))

    def _link_quality(self) -> tuple[int, int]:
        """SYS_STATUS ``drop_rate_comm`` (centi-percent) and ``errors_comm``: frames
        that did not decode (CRC, truncated) or were refused (signing, spoofed
        system id), of those and the messages passed on, since the start."""
        s = self.transport.stats
        bad = s["rx_bad_crc"] + s["rx_truncated"] + sum(s[k] for k in REJECT_KEYS)
        total = bad + s["rx_msgs"]
        return (int(10000 * bad / total) if total else 0), bad

    def counter_messages(self) -> list[M.MAVLink_message]:
        """The NAMED_VALUE_INT rows of :data:`COUNTER_ROWS` now (int32, saturated)."""
        st = self.stats()
        ms = self.streams._ms()
        return [self.mav.named_value_int_encode(ms, name.encode(),
                                                min(2**31 - 1, sum(st[k] for k in keys)))
                for name, keys in COUNTER_ROWS]

    # --------------------------------------------------------------- poll
    def poll(self, t: float) -> None:
        """One link tick at HAL time ``t`` (never blocks)."""
        with self._lock:
            if self._closed:
                return
            self._poll(float(t))

    def _poll(self, t: float) -> None:
        sl = self.stats_local
        sl["polls"] += 1
        tr = self.transport
        for msg, addr in tr.receive(t):
            self._dispatch(msg, addr, t)
        tr.expire_peers(t)
        self.commands.poll(t)
        self._events()
        st = self.streams
        # the newest record only when a message needs it (the streams run at
        # up to 50 Hz; the link may poll every tick)
        seq = 0
        if not st.have_record or st.any_due(t):
            seq = self.port.latest(self._rec)
        if seq and seq != self._rec_seq:
            self._rec_seq = seq
            st.update(self._rec, t)
        else:
            st.update(None, t)
        for mid in st.due(t):
            m = self.streams.build(mid)
            if m is not None:
                self.send(m)
                if mid == M.MAVLINK_MSG_ID_NAMED_VALUE_INT:
                    for c in self.counter_messages():
                        self.send(c)
        for svc in (self.mission, self.params):
            if svc is not None:
                try:
                    svc.poll(t)
                except Exception as exc:  # a service bug must not stop the link
                    self._service_error(svc, exc)

    def _dispatch(self, msg: M.MAVLink_message, addr: tuple[str, int], t: float) -> None:
        sl = self.stats_local
        sysid = msg.get_srcSystem()
        # (frames of our own system id never get here: the transport drops them)
        mid = msg.get_msgId()
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.type == M.MAV_TYPE_GCS:
                if self.signer is not None and not msg._signed:
                    # accepted unsigned (link.signing.allow_unsigned), but proof of
                    # nothing: it must not hold off the link-loss failsafe
                    sl["unsigned_heartbeats"] += 1
                    return
                sl["gcs_heartbeats"] += 1
                self.last_gcs_heartbeat_t = t
            return
        if self.signer is not None and not msg._signed:
            sl["unhandled"] += 1  # RADIO_STATUS accepted unsigned: nothing to do with it
            return
        ts = getattr(msg, "target_system", None)
        if ts is not None and ts not in (0, self.cfg.system_id):
            sl["ignored_target"] += 1
            return
        tc = getattr(msg, "target_component", None)
        if tc is not None and tc not in (0, self.cfg.component_id):
            sl["ignored_target"] += 1
            return
        origin = Origin(addr, sysid, msg.get_srcComponent())
        sl["dispatched"] += 1
        for svc in (self.mission, self.params):
            if svc is None:
                continue
            try:
                if svc.handle(msg, t, origin):
                    return
            except Exception as exc:
                self._service_error(svc, exc)
                return
        if self.commands.handle(msg, origin, t):
            return
        sl["unhandled"] += 1

    def _service_error(self, svc: Any, exc: Exception) -> None:
        self.stats_local["service_errors"] += 1
        self.last_service_error = f"{type(svc).__name__}: {type(exc).__name__}: {exc}"

    def _events(self) -> None:
        seq, new = self.port.events_since(self._ev_seq)
        self._ev_seq = seq
        if new:
            self._ev_backlog.extend(new)
        n = min(len(self._ev_backlog), self.cfg.statustext_per_poll)
        for sev, text in self._ev_backlog[:n]:
            self.statustext(int(sev), str(text))
        del self._ev_backlog[:n]
        self.stats_local["events_deferred"] = len(self._ev_backlog)

    # -------------------------------------------------------------- other
    def stats(self) -> dict[str, int]:
        """All counters: transport (rx_*, tx_*), commands (cmd_*), service."""
        out = dict(self.transport.stats)
        out.update({f"cmd_{k}": v for k, v in self.commands.stats.items()})
        out.update(self.stats_local)
        out["peers"] = len(self.transport.peers)
        out["pending_commands"] = len(self.commands.pending)
        return out

    def close(self) -> None:
        """Close the socket; later polls do nothing."""
        with self._lock:
            self._closed = True
            self.transport.close()
