"""Real-time SITL under a MAVLink flood: the control chain beside the same flight unflooded.

Usage::

    python benchmarks/sitl_flood.py [--duration 30] [--rate 10000] [--repeat 2] [--json]

Flies ``python -m flightsw sitl --realtime`` (benchmarks/sitl_realtime.py's
run) with MAVLink 2 signing on (a key made for the run), alternately plain and
with a flood of hostile datagrams at ``--rate`` per second for the whole
flight sent to the vehicle's link from a child process
(``tests/flightsw/link/flood.py``: random bytes, truncated and corrupted
frames, spoofed system ids, unsigned and wrongly signed commands, crafted
headers). The same command, the same settings, one after the other, repeated
``--repeat`` times, the load average printed beside each figure: the
difference between the two columns is the flood's cost, the spread between
repeats is the machine's.

Reports per run: slips, tick-start jitter p99, the control chain per tick
(the executive's ``chain_us``) mean and p99, the link's counters (datagrams
read and dropped, frames refused unsigned or badly signed), whether a
failsafe was taken, and the flight's errors.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

from sitl_realtime import run  # noqa: E402

from tests.flightsw.link.flood import Flood  # noqa: E402


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def one(duration: float, rate: float, key: Path, flooded: bool) -> dict:
    port = _free_udp_port()
    extra = ["--link-port", str(port), "--signing-key", str(key)]
    if flooded:
        # the flood covers the start-up (schedule load, warm-up) and the flight
        with Flood(("127.0.0.1", port), rate_pps=rate, duration_s=duration + 15.0) as f:
            r = run(duration, None, extra)
            f.proc.kill()
        r["flood_rate_pps"] = rate
    else:
        r = run(duration, None, extra)
        r["flood_rate_pps"] = 0
    s = json.loads((Path(r["out"]) / "summary.json").read_text())
    link = s.get("link") or {}
    r["link"] = {k: v for k, v in link.items() if k.startswith("rx_") or k in (
        "dispatched", "cmd_accepted", "cmd_denied", "gcs_heartbeats")}
    r["final_mode"] = s.get("final_mode")
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="s of flight per run")
    ap.add_argument("--rate", type=float, default=10_000.0, help="flood datagrams per second")
    ap.add_argument("--repeat", type=int, default=2, help="pairs of runs (plain, flooded)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="sitl_flood_"))
    key = tmp / "signing.key"
    key.write_text(os.urandom(32).hex() + "\n")
    rows = []
    for _ in range(a.repeat):
        for flooded in (False, True):
            rows.append(one(a.duration, a.rate, key, flooded))
            r = rows[-1]
            if not a.json:
                lk = r["link"]
                print(f"{'flooded' if flooded else 'plain  '} load {r['load_before'][0]:.2f}: "
                      f"slips {r['slips']}, jitter p99 {r['jitter_us']['p99']:.0f} us, chain "
                      f"mean {r['chain_mean_us']:.0f} us p99 {r['chain_p99_us']:.0f} us; "
                      f"link rx {lk.get('rx_datagrams', 0)} datagrams, refused unsigned "
                      f"{lk.get('rx_unsigned', 0)}, bad signature "
                      f"{lk.get('rx_bad_signature', 0)}; failsafe {r['failsafe']}, mode "
                      f"{r['final_mode']}, max alt error {r['max_alt_error_m']:.3f} m",
                      flush=True)
    if a.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
