"""The ground link under a flood: poll cost and what gets through.

Usage::

    python benchmarks/link_flood.py [--rate 10000] [--duration 10] [--hz 50] [--signed] [--json]

A :class:`~flightsw.link.service.LinkService` (the mission and parameter
services, a :class:`~flightsw.link.port.FakeVehicle`, config/link.yaml on an
ephemeral loopback port) is polled at ``--hz`` (50 Hz: the lockstep link
task's rate) on the wall clock. For ``--quiet`` seconds it hears only a
ground station; then a child process (``tests/flightsw/link/flood.py``)
sends ``--rate`` hostile datagrams a second for ``--duration`` s: random
bytes, truncated frames, broken CRCs, unknown ids, valid frames with NaN and
infinite fields, spoofed system ids, crafted datagrams of frame headers
every 10 bytes, wrongly signed commands. Throughout, the ground station (in
this process, signed with ``--signed``) sends a REQUEST_MESSAGE every 100 ms.
The flood comes from one address (``--sources N``: N addresses in turn), so
the per-source limit (``rate_limit`` of config/link.yaml) drops most of it
unread; ``--no-rate-limit`` turns the limit off to measure the parsing path
(what a flood from more addresses than the limit keeps buckets for costs).

Reported: each poll's wall time and its thread's CPU time (p50, p99, max;
the difference is the scheduler's: 2 shared cores) quiet and under the flood,
the polls' duty (time in poll / wall time), the link's counters, the
datagrams the flooder sent and the vehicle read (the rest the kernel dropped
at the socket buffer: the link reads at most ``max_datagrams_per_poll`` per
poll), the station's commands answered, and the load average before and
after (2 shared cores: a busy machine shows in the tails).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _pcts(us: list[float]) -> dict:
    if not us:
        return {"n": 0}
    a = np.asarray(us)
    return {"n": int(a.size), "p50_us": round(float(np.percentile(a, 50)), 1),
            "p99_us": round(float(np.percentile(a, 99)), 1), "max_us": round(float(a.max()), 1),
            "mean_us": round(float(a.mean()), 1)}


def run(rate: float, duration: float, hz: float, quiet: float, signed: bool,
        rate_limit: bool = True, sources: int = 1) -> dict:
    from pymavlink.dialects.v20 import common as M

    from flightsw.link.port import FakeVehicle
    from flightsw.link.service import LinkService, load_link_config
    from tests.flightsw.link.flood import Flood

    key = bytes(range(32))
    keyfile = None
    if signed:
        keyfile = Path(tempfile.mkdtemp()) / "key.hex"
        keyfile.write_text(key.hex())
    cfg = dataclasses.replace(load_link_config(signing_key=keyfile), bind_host="127.0.0.1",
                              bind_port=0, endpoints=())
    if not rate_limit:
        cfg = dataclasses.replace(cfg, rate_limit=None)
    v = FakeVehicle(auto_complete=True)
    v.set_state(alt=1000.0, airspeed=100.0)
    wall0 = time.time()
    svc = LinkService(v, cfg, 0.0, signing_epoch_unix_s=wall0)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    if signed:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    dec = M.MAVLink(None)
    load0 = os.getloadavg()
    dt = 1.0 / hz
    polls = {"quiet": [], "flood": []}
    cpu = {"quiet": [], "flood": []}
    asked = {"quiet": 0, "flood": 0}
    answered = {"quiet": 0, "flood": 0}
    busy = {"quiet": 0.0, "flood": 0.0}
    span = {"quiet": 0.0, "flood": 0.0}
    flood = Flood(svc.address, rate, duration, sources=sources)
    t_start = time.monotonic()
    t_flood = t_start + quiet
    t_end = t_flood + duration
    k = 0
    flooding = False
    phase_t0 = t_start
    while True:
        now = time.monotonic()
        if now >= t_end:
            break
        if not flooding and now >= t_flood:
            span["quiet"] = now - phase_t0
            phase_t0 = now
            flood.__enter__()
            flooding = True
        phase = "flood" if flooding else "quiet"
        if k % max(1, round(0.1 * hz)) == 0:
            if k % round(hz) == 0:
                gcs.sendto(mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                0).pack(mav), svc.address)
            buf = mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0,
                                          0).pack(mav)
            mav.seq = (mav.seq + 1) % 256
            gcs.sendto(buf, svc.address)
            asked[phase] += 1
        t0, c0 = time.perf_counter(), time.thread_time()
        svc.poll(now - t_start)
        el = time.perf_counter() - t0
        cpu[phase].append((time.thread_time() - c0) * 1e6)
        polls[phase].append(el * 1e6)
        busy[phase] += el
        while True:
            try:
                data = gcs.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            try:
                m = dec.decode(bytearray(data))
            except Exception:
                continue
            if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
                answered[phase] += 1
        k += 1
        nxt = t_start + k * dt
        left = nxt - time.monotonic()
        if left > 0:
            time.sleep(left)
    span["flood"] = time.monotonic() - phase_t0
    sent = flood.wait() if flooding else 0
    load1 = os.getloadavg()
    st = svc.stats()
    svc.close()
    gcs.close()
    keys = ("rx_datagrams", "rx_bytes", "rx_msgs", "rx_frames", "rx_bad_crc", "rx_truncated",
            "rx_junk_bytes", "rx_unknown_msgid", "rx_limited_polls",
            "rx_frame_budget_cuts", "rx_unsigned", "rx_unsigned_allowed", "rx_bad_signature",
            "rx_replayed", "rx_old_timestamp", "rx_spoofed_sysid", "rx_rate_limited",
            "rx_msg_budget_drops", "cmd_commands",
            "cmd_accepted", "cmd_denied", "cmd_unsupported", "ignored_target",
            "service_errors")
    return {
        "rate_pps": rate, "duration_s": duration, "poll_hz": hz, "signed": signed,
        "sources": sources,
        "rate_limit": None if cfg.rate_limit is None else dataclasses.asdict(cfg.rate_limit),
        "max_msgs_per_poll": cfg.max_msgs_per_poll,
        "max_datagrams_per_poll": cfg.max_datagrams_per_poll,
        "max_frames_per_poll": cfg.max_frames_per_poll,
        "quiet_poll": _pcts(polls["quiet"]), "flood_poll": _pcts(polls["flood"]),
        "quiet_poll_cpu": _pcts(cpu["quiet"]), "flood_poll_cpu": _pcts(cpu["flood"]),
        "flood_duty": round(busy["flood"] / span["flood"], 3) if span["flood"] else None,
        "flood_sent": sent, "vehicle_read_datagrams": st["rx_datagrams"],
        "station_commands": asked, "station_acks": answered,
        "counters": {k: st[k] for k in keys},
        "loadavg_before": [round(x, 2) for x in load0],
        "loadavg_after": [round(x, 2) for x in load1],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=10_000.0, help="flood datagrams per second")
    ap.add_argument("--duration", type=float, default=10.0, help="flood seconds")
    ap.add_argument("--quiet", type=float, default=2.0, help="seconds without the flood first")
    ap.add_argument("--hz", type=float, default=50.0, help="link polls per second")
    ap.add_argument("--signed", action="store_true", help="signing on (vehicle and station)")
    ap.add_argument("--sources", type=int, default=1,
                    help="flood from this many source addresses")
    ap.add_argument("--no-rate-limit", action="store_true",
                    help="no per-source limit (the flood parsed as if from many addresses)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    r = run(a.rate, a.duration, a.hz, a.quiet, a.signed, not a.no_rate_limit, a.sources)
    if a.json:
        print(json.dumps(r, indent=1))
        return 0
    print(f"link flood: {a.rate:g} datagrams/s for {a.duration:g} s, polls at {a.hz:g} Hz, "
          f"signing {'on' if a.signed else 'off'}, per-source limit "
          f"{'off' if a.no_rate_limit else 'on'}, {a.sources} source address(es)")
    for ph in ("quiet", "flood"):
        for kind in ("", "_cpu"):
            p = r[f"{ph}_poll{kind}"]
            what = "wall" if not kind else "cpu "
            print(f"  poll {ph:5s} {what}: n {p['n']}, p50 {p.get('p50_us')} us, "
                  f"p99 {p.get('p99_us')} us, max {p.get('max_us')} us")
    print(f"  duty under flood {r['flood_duty']}; flooder sent {r['flood_sent']}, vehicle read "
          f"{r['vehicle_read_datagrams']} datagrams")
    print(f"  station commands answered: quiet {r['station_acks']['quiet']}/"
          f"{r['station_commands']['quiet']}, flood {r['station_acks']['flood']}/"
          f"{r['station_commands']['flood']}")
    print("  counters: " + ", ".join(f"{k} {v}" for k, v in r["counters"].items()))
    print(f"  load average before {r['loadavg_before']}, after {r['loadavg_after']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
