"""Hostile MAVLink traffic for the link's tests and benchmarks: what to send, and a flooder.

``hostile_datagrams(seed)`` is a mix of what an attacker or a broken radio
sends (random bytes, truncated frames, broken CRCs, frames of unknown ids,
frames of valid messages with nonsense fields, spoofed system ids, a crafted
datagram of frame headers every 10 bytes, unsigned and wrongly signed
commands). ``flood(address, rate_pps, duration_s)`` sends them at a rate from
this thread; ``Flood`` runs that in a child process (``python -m
tests.flightsw.link.flood HOST:PORT --rate R --duration S``) so the flooder
does not share the vehicle's interpreter (the GIL). Use from a test::

    from tests.flightsw.link.flood import Flood
    with Flood(("127.0.0.1", port), rate_pps=10_000, duration_s=10.0, sources=1) as f:
        ...  # fly / poll the link
    print(f.sent)  # datagrams sent (read from the child's output)
"""

from __future__ import annotations

import argparse
import math
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as M

ROOT = Path(__file__).resolve().parents[3]
VEHICLE_SYSID = 1
NAN, INF = math.nan, math.inf


def _frames(rng: random.Random, sysid: int, compid: int, key: bytes | None = None) -> list[bytes]:
    """Valid frames (right CRC) of messages the vehicle handles, fields nonsense."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = rng.randrange(1, 2**40)
    f = [NAN, INF, -INF, 1e38, -1e38, 0.0, 1.0, -1.0, 21196.0]

    def p() -> float:
        return rng.choice(f)

    msgs = [
        mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, p(), p(), p(), p(), p(),
                                p(), p()),
        mav.command_long_encode(1, 1, rng.randrange(65536), 0, p(), p(), p(), p(), p(), p(), p()),
        mav.command_int_encode(1, 1, rng.randrange(256), M.MAV_CMD_DO_REPOSITION, 0, 0, p(), p(),
                               p(), p(), rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31),
                               p()),
        mav.param_set_encode(1, 1, b"NAV_STALE_S", p(), rng.randrange(256)),
        mav.mission_item_int_encode(1, 1, rng.randrange(65536), rng.randrange(256),
                                    rng.randrange(65536), 0, 1, p(), p(), p(), p(),
                                    rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31), p(),
                                    rng.randrange(256)),
        mav.mission_count_encode(1, 1, rng.randrange(65536), rng.randrange(256)),
        mav.set_mode_encode(1, rng.randrange(256), rng.randrange(2**32)),
        mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
    ]
    return [m.pack(mav) for m in msgs]


def hostile_datagrams(seed: int = 0, n: int = 256) -> list[bytes]:
    """``n`` datagrams of hostile input (deterministic for a seed)."""
    rng = random.Random(seed)
    good = _frames(rng, 255, 190)
    spoof = _frames(rng, VEHICLE_SYSID, 1) + _frames(rng, VEHICLE_SYSID, 190)
    badsig = _frames(rng, 255, 190, key=bytes(rng.randrange(256) for _ in range(32)))
    crafted = bytes([0xFD, 0xFF, 0, 0, 0, 255, 190, 0, 0, 0]) * 140  # headers every 10 bytes
    out = []
    for _ in range(n):
        k = rng.randrange(9)
        if k == 0:
            out.append(os.urandom(rng.randrange(1, 300)))
        elif k == 1:
            g = rng.choice(good)
            out.append(g[:rng.randrange(1, len(g))])
        elif k == 2:
            g = bytearray(rng.choice(good))
            g[rng.randrange(len(g))] ^= 1 << rng.randrange(8)
            out.append(bytes(g))
        elif k == 3:
            out.append(bytes([0xFD, 4, 0, 0, 0, 255, 190, 0x99, 0x99, 0x99, 1, 2, 3, 4, 5, 6]))
        elif k == 4:
            out.append(rng.choice(good))
        elif k == 5:
            out.append(rng.choice(spoof))
        elif k == 6:
            out.append(crafted)
        elif k == 7:
            out.append(rng.choice(badsig))
        else:
            out.append(b"".join(rng.choice(good) for _ in range(rng.randrange(2, 6))))
    return out


def flood(address: tuple[str, int], rate_pps: float, duration_s: float,
          datagrams: list[bytes] | None = None, seed: int = 0, sources: int = 1) -> int:
    """Send ``datagrams`` (default :func:`hostile_datagrams`) round robin to
    ``address`` at ``rate_pps`` for ``duration_s`` (paced every millisecond),
    from ``sources`` sockets in turn (each its own source address: more than
    the link's ``rate_limit.max_sources`` defeats the per-source limit);
    returns how many were sent. Uses the monotonic clock (test code)."""
    data = datagrams or hostile_datagrams(seed)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(max(1, sources))]
    sent, k = 0, 0
    t0 = time.monotonic()
    try:
        while True:
            now = time.monotonic() - t0
            if now >= duration_s:
                break
            due = int(now * rate_pps) + 1
            while sent < due:
                try:
                    socks[sent % len(socks)].sendto(data[k], address)
                except OSError:
                    pass  # ECONNREFUSED from an earlier datagram, or ENOBUFS
                k = (k + 1) % len(data)
                sent += 1
            time.sleep(0.001)
    finally:
        for sock in socks:
            sock.close()
    return sent


class Flood:
    """:func:`flood` in a child process, started on entry, waited for on exit.

    ``sent`` is the number of datagrams the child sent (after exit).
    """

    def __init__(self, address: tuple[str, int], rate_pps: float = 10_000.0,
                 duration_s: float = 10.0, seed: int = 0, sources: int = 1):
        self.cmd = [sys.executable, "-m", "tests.flightsw.link.flood",
                    f"{address[0]}:{address[1]}", "--rate", str(rate_pps),
                    "--duration", str(duration_s), "--seed", str(seed),
                    "--sources", str(sources)]
        self.duration_s = duration_s
        self.proc: subprocess.Popen | None = None
        self.sent = 0

    def __enter__(self) -> Flood:
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(self.cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                     text=True)
        return self

    def wait(self) -> int:
        out, _ = self.proc.communicate(timeout=self.duration_s + 30.0)
        self.sent = int(out.split()[-1]) if out.strip() else 0
        return self.sent

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.returncode is None:
            if exc[0] is not None:
                self.proc.kill()
            self.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("address", help="HOST:PORT of the vehicle's link")
    ap.add_argument("--rate", type=float, default=10_000.0, help="datagrams per second")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sources", type=int, default=1, help="source sockets (addresses)")
    a = ap.parse_args(argv)
    host, _, port = a.address.rpartition(":")
    print(flood((host, int(port)), a.rate, a.duration, seed=a.seed, sources=a.sources))
    return 0


if __name__ == "__main__":
    sys.exit(main())
