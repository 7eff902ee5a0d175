"""Lockstep SITL speed: real-time factor of both processes and where the wall time goes.

Usage::

    python benchmarks/sitl_lockstep.py [--json] [--duration S] [--repeat N] [--no-link]

Runs ``python -m flightsw sitl --lockstep`` (the simulator, ``python -m sim
serve``, as its own process; the executive with the control chain on the SITL
HAL) over the default mission (587 s simulated, or ``--duration``), and
reports the real-time factor, simulated seconds over the executive's wall
time (``realtime_factor``; ``realtime_factor_end_to_end`` also counts start-up:
imports, the gain schedule, the server's model), and per tick (microseconds):

- ``fsw_tasks_us``: the flight-software tasks (chain and telemetry; per task in
  ``tasks_us``), from the executive's statistics;
- ``exchange_us``: the HAL's lockstep exchange, ACTUATORS sent until its STATE
  is taken, split into ``server_step_us`` (``sim.step``), ``server_wire_us``
  (the server's datagram handling around the step) and ``udp_roundtrip_us``
  (the rest: the two loopback datagrams, the wake-ups of both processes, the
  server's receive loop);
- ``executive_hal_us``: everything else on the client (the executive's
  scheduling and bookkeeping, timing, HAL calls).

The server's figures come from its ``sim serve stats:`` line at exit. With
``--repeat N`` the best run (highest factor) is reported, with all factors.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_once(duration: float | None = None, keep: str | None = None,
             link: bool = True) -> dict:
    out = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="sitl_ls_"))
    out.mkdir(parents=True, exist_ok=True)
    stats_path = out / "executive_stats.json"
    cmd = [sys.executable, "-m", "flightsw", "sitl", "--lockstep", "--no-plots",
           "--out", str(out), "--stats-json", str(stats_path)]
    # the ground link as the default flight has it (on a private port), or not
    cmd += ["--link-port", "0"] if link else ["--no-link"]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    load0 = os.getloadavg()
    w0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - w0
    load1 = os.getloadavg()
    if not stats_path.exists():
        raise RuntimeError(f"flightsw sitl failed ({proc.returncode}): {proc.stderr[-2000:]}")
    st = json.loads(stats_path.read_text())
    summary = json.loads((out / "summary.json").read_text())
    srv = {}
    for line in proc.stderr.splitlines():
        if line.startswith("sim serve stats: "):
            srv = json.loads(line[len("sim serve stats: "):])
    ticks = st["ticks"]
    exe_wall = st["wall_time_s"]
    per_tick = exe_wall / ticks * 1e6
    tasks = {k: v["mean_us"] * v["runs"] / ticks for k, v in st["tasks"].items()}
    fsw = sum(tasks.values())
    hal = summary.get("hal", {})
    exch = hal.get("exchange_s", 0.0) / ticks * 1e6
    steps = max(srv.get("steps", 0), 1)
    step = srv.get("step_s", 0.0) / steps * 1e6
    busy = srv.get("busy_s", 0.0) / steps * 1e6
    return {
        "sim_time_s": st["sim_time_s"],
        "wall_time_s": exe_wall,
        "realtime_factor": st["sim_time_s"] / exe_wall,
        "realtime_factor_end_to_end": summary["duration_s"] / wall,
        "end_to_end_wall_s": wall,
        "ticks": ticks,
        "tick_us": per_tick,
        "fsw_tasks_us": fsw,
        "tasks_us": tasks,
        "exchange_us": exch,
        "server_step_us": step,
        "server_wire_us": busy - step,
        "udp_roundtrip_us": exch - busy,
        "executive_hal_us": per_tick - fsw - exch,
        "resends": hal.get("resends"),
        "slips": st["slips"],
        "max_alt_error_m": summary.get("max_alt_error_m"),
        "max_path_error_m": summary.get("max_path_error_m"),
        "server": srv,
        "load_before": list(load0),
        "load_after": list(load1),
        "exit_code": proc.returncode,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the mission)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--keep", metavar="DIR", default=None)
    ap.add_argument("--no-link", action="store_true",
                    help="fly without the ground link (the default flight has it)")
    a = ap.parse_args(argv)
    runs = [run_once(a.duration, a.keep, not a.no_link) for _ in range(max(1, a.repeat))]
    r = max(runs, key=lambda x: x["realtime_factor"])
    r["factors"] = [x["realtime_factor"] for x in runs]
    if a.json:
        print(json.dumps(r, indent=1))
        return 0
    print(f"lockstep SITL, {r['sim_time_s']:.0f} s simulated in {r['wall_time_s']:.1f} s: "
          f"{r['realtime_factor']:.1f}x real time ({r['realtime_factor_end_to_end']:.1f}x with "
          f"start-up; load {r['load_before'][0]:.2f} -> {r['load_after'][0]:.2f}; runs "
          + ", ".join(f"{f:.1f}x" for f in r["factors"]) + ")")
    print(f"per tick {r['tick_us']:.0f} us:")
    print(f"  flight-software tasks     {r['fsw_tasks_us']:6.1f} us  ("
          + ", ".join(f"{k} {v:.1f}" for k, v in r["tasks_us"].items()) + ")")
    print(f"  lockstep exchange         {r['exchange_us']:6.1f} us")
    print(f"    server sim.step         {r['server_step_us']:6.1f} us")
    print(f"    server wire handling    {r['server_wire_us']:6.1f} us")
    print(f"    UDP round trip, wake-up {r['udp_roundtrip_us']:6.1f} us")
    print(f"  executive + HAL overhead  {r['executive_hal_us']:6.1f} us")
    print(f"flight: max alt error {r['max_alt_error_m']:.3f} m, max path error "
          f"{r['max_path_error_m']:.3f} m, slips {r['slips']}, resends {r['resends']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
