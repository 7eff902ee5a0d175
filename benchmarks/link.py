"""Ground-link speed: command round trip, parameter download, mission upload, the chain beside it.

Usage::

    python benchmarks/link.py [--json] [--commands N] [--repeat R] [--duration S]

Runs ``python -m flightsw sitl --realtime`` (the simulator as its own process,
the flight software on the wall clock with every telemetry stream at its
default rate, config/link.yaml) on private ports, and measures from a ground
station (``gcs_tools``' link: MAVLink 2 over UDP on loopback):

- ``command_rtt_ms``: COMMAND_LONG (MAV_CMD_REQUEST_MESSAGE for
  AUTOPILOT_VERSION, a command the vehicle completes itself) sent until its
  COMMAND_ACK arrives, over ``--commands`` commands: p50, p99, max;
- ``arm_rtt_ms``: the same for COMPONENT_ARM_DISARM (already armed: it goes
  through the vehicle's port and the commander task, between ticks);
- ``param_download_s``: PARAM_REQUEST_LIST until every index is in;
- ``mission_upload_s``: a 50-item mission (the start's two items and 48 hold
  waypoints) from MISSION_COUNT to MISSION_ACK;
- ``chain_p99_us``: the control chain's p99 over the whole flight (the
  executive's ``chain_us``), with ``slips``; beside it the same flight (same
  duration, mission and settings) with ``--no-link``, run right after it:
  the peer that isolates what the link costs the chain.

Each figure is the spread over ``--repeat`` runs, with the load average
before and after. There is no peer on this machine (no PX4 SITL); the
targets of issue 10 are the reference: ACK p99 < 20 ms, parameters < 1 s, 50
items < 1 s, chain p99 < 1 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mission_50() -> dict:
    from src_common.config import load_yaml, resolve_config

    m = load_yaml(resolve_config("thesis_hold", "missions"))
    m["legs"] = [{"type": "hold", "duration_s": 5.0} for _ in range(48)]
    return m


def _flight(duration: float, extra: list[str]) -> tuple[subprocess.Popen, Path]:
    out = Path(tempfile.mkdtemp(prefix="link_bench_"))
    cmd = [sys.executable, "-m", "flightsw", "sitl", "--realtime", "--duration", str(duration),
           "--no-plots", "--progress", "0", "--out", str(out), "--stats-json",
           str(out / "executive_stats.json"), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL), out


def _chain(proc: subprocess.Popen, out: Path, duration: float) -> dict:
    proc.wait(timeout=duration + 120.0)
    st = json.loads((out / "executive_stats.json").read_text())
    return {"chain_p99_us": st["chain_us"]["p99"], "chain_mean_us": st["chain_us"]["mean"],
            "slips": st["slips"], "ticks": st["ticks"]}


def run_once(n_commands: int, duration: float) -> dict:
    from pymavlink.dialects.v20 import common as M

    from gcs_tools.link import Link, parse_address
    from gcs_tools.mission import home_position, upload
    from gcs_tools.params import fetch_all
    from src_common.mission_items import mission_to_items

    port = _free_port()
    load0 = os.getloadavg()
    proc, out = _flight(duration, ["--link-port", "0", "--gcs", f"127.0.0.1:{port}"])
    res: dict = {}
    try:
        with Link(parse_address(f"udpin:127.0.0.1:{port}")) as link:
            link.connect(120.0)
            link.pump(2.0)  # streams running, the GCS heard

            def rtt(command: int, *params: float) -> float:
                p = list(params) + [0.0] * (7 - len(params))
                t0 = time.perf_counter()
                link.send(M.MAVLink_command_long_message(link.target_system, 1, command, 0, *p))
                ack = link.wait(lambda m: m.command == command, 2.0, ("COMMAND_ACK",))
                if ack is None:
                    raise RuntimeError(f"no COMMAND_ACK to command {command}")
                return (time.perf_counter() - t0) * 1e3

            req = [rtt(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
                   for _ in range(n_commands)]
            arm = [rtt(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) for _ in range(n_commands)]
            t0 = time.perf_counter()
            params = fetch_all(link, 5.0)
            res["param_download_s"] = time.perf_counter() - t0
            res["params"] = len(params)
            home = home_position(link, 5.0)
            items = mission_to_items(_mission_50(), home)
            t0 = time.perf_counter()
            upload(link, items)
            res["mission_upload_s"] = time.perf_counter() - t0
            res["mission_items"] = len(items)
        res["command_rtt_ms"] = _spread(req)
        res["arm_rtt_ms"] = _spread(arm)
    except BaseException:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        raise
    # the flight runs to its end with the link open (streams at their default
    # rates, the station heard), then the same flight without the link
    res.update(_chain(proc, out, duration))
    proc, out = _flight(duration, ["--no-link"])
    res["no_link"] = _chain(proc, out, duration)
    res["load_before"] = list(load0)
    res["load_after"] = list(os.getloadavg())
    return res


def _spread(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "n": int(a.size)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--commands", type=int, default=200, help="commands per kind (default 200)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0,
                    help="simulated seconds of each flight, with and without the link "
                         "(default 60)")
    a = ap.parse_args(argv)
    runs = [run_once(a.commands, a.duration) for _ in range(a.repeat)]
    if a.json:
        print(json.dumps({"runs": runs}, indent=2))
        return 0
    for i, r in enumerate(runs):
        c, m = r["command_rtt_ms"], r["arm_rtt_ms"]
        print(f"run {i + 1}: load {r['load_before'][0]:.2f} -> {r['load_after'][0]:.2f}")
        print(f"  COMMAND_LONG -> ACK (request message) p50 {c['p50']:.2f} ms, p99 "
              f"{c['p99']:.2f} ms, max {c['max']:.2f} ms (n {c['n']})")
        print(f"  COMMAND_LONG -> ACK (arm, through the vehicle) p50 {m['p50']:.2f} ms, p99 "
              f"{m['p99']:.2f} ms, max {m['max']:.2f} ms")
        print(f"  parameter download {r['param_download_s'] * 1e3:.0f} ms ({r['params']} "
              f"params); {r['mission_items']}-item upload {r['mission_upload_s'] * 1e3:.0f} ms")
        p = r["no_link"]
        print(f"  control chain p99 {r['chain_p99_us']:.0f} us (mean {r['chain_mean_us']:.0f}), "
              f"slips {r['slips']}; the same flight without the link: p99 "
              f"{p['chain_p99_us']:.0f} us (mean {p['chain_mean_us']:.0f}), slips {p['slips']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
