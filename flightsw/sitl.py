"""``python -m flightsw sitl``: the simulator as its own process, the flight software on SITL.

Starts ``python -m sim serve`` on a free loopback port, connects the SITL HAL,
runs the fixed-rate executive with the control chain (nav input, guidance,
controller, allocator, actuator output), telemetry and health as tasks, flies
the mission, stops both cleanly and writes a log, plots and a summary.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from flightsw.vehicle import FlightApp, summarise
from sim.config import Section, load_yaml, resolve_config


def _cpu_times() -> dict[int, tuple[int, int]]:
    """(idle, total) jiffies per CPU from /proc/stat ({} where unavailable)."""
    out = {}
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("cpu") and line[3].isdigit():
                    name, *vals = line.split()
                    v = [int(x) for x in vals]
                    out[int(name[3:])] = (v[3] + (v[4] if len(v) > 4 else 0), sum(v))
    except (OSError, ValueError, IndexError):
        return {}
    return out


def pick_cpu(window_s: float = 0.1) -> int | None:
    """The allowed CPU with the most idle time over ``window_s`` (None: no choice)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    if len(allowed) < 2:
        return None
    a = _cpu_times()
    time.sleep(window_s)
    b = _cpu_times()
    best, best_idle = allowed[0], -1.0
    for c in allowed:
        if c in a and c in b and b[c][1] > a[c][1]:
            idle = (b[c][0] - a[c][0]) / (b[c][1] - a[c][1])
            if idle > best_idle:
                best, best_idle = c, idle
    return best


def _pin(args) -> set[int] | None:
    """Pin this process (and so the server it starts) to one CPU in lockstep.

    In lockstep the two processes take strict turns, so one CPU loses no
    parallelism, and each hand-over becomes a local context switch instead of
    a wake-up of the other CPU (costly on a VM, and at the mercy of whatever
    else runs there). Returns the previous affinity, to restore.
    """
    choice = args.cpu
    if choice == "none" or (choice == "auto" and args.realtime):
        return None
    if not hasattr(os, "sched_setaffinity"):
        return None
    before = os.sched_getaffinity(0)
    cpu = pick_cpu() if choice == "auto" else int(choice)
    if cpu is None:
        return None
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError:
        return None
    return before


def _set_rt_priority(prio: int) -> str | None:
    """SCHED_FIFO at ``prio`` for this process (inherited by the server it starts).

    What flight software does on a Linux board (ArduPilot's main loop runs
    SCHED_FIFO): on a shared machine the 100 Hz loop then preempts ordinary
    processes instead of queueing behind them. Needs root or CAP_SYS_NICE;
    returns the reason when it could not be set (the run goes on without).
    """
    if prio <= 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "no sched_setscheduler on this platform"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (OSError, PermissionError) as exc:
        return f"SCHED_FIFO {prio}: {exc}"
    return None


def _hold_dma_latency(us: int) -> int | None:
    """Hold a PM QoS CPU latency request of ``us`` microseconds for the run.

    Writing to /dev/cpu_dma_latency (and keeping it open) keeps idle CPUs out
    of the idle states slower to leave than ``us``: on a virtual machine with
    the haltpoll driver, 0 makes an idle vCPU poll instead of halting, so a
    timer wake-up is not delayed by the host (what cyclictest does). Costs
    host CPU while held; nothing in this machine's processes. Returns the fd
    (close it to release), or None when not possible.
    """
    if us < 0:
        return None
    try:
        import struct

        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
        os.write(fd, struct.pack("i", us))
        return fd
    except OSError as exc:
        print(f"flightsw sitl: /dev/cpu_dma_latency: {exc}", file=sys.stderr)
        return None


def _start_server(args) -> tuple[subprocess.Popen, int]:
    cmd = [sys.executable, "-m", "sim", "serve", "--port", "0",
           "--realtime" if args.realtime else "--lockstep", "--speed", str(args.speed),
           "--turbulence", args.turbulence, "--seed", str(args.seed), "--idle-exit", "30"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line.startswith("listening"):
        proc.kill()
        raise RuntimeError(f"simulator did not start: {line!r}")
    port = int(line.split()[1].rsplit(":", 1)[1])
    return proc, port


def main(argv: list[str] | None = None) -> int:
    from flightsw.executive import Executive, add_stats_argument, load_executive_config
    from flightsw.hal.config import load_sitl_config
    from flightsw.hal.sitl import SitlHal

    ap = argparse.ArgumentParser(prog="python -m flightsw sitl", description=__doc__)
    ap.add_argument("--config", default="sitl", help="flight config (config/flight/NAME.yaml)")
    ap.add_argument("--mission", default=None, help="mission YAML or name (default: config's)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--lockstep", action="store_true", default=True)
    g.add_argument("--realtime", action="store_true")
    ap.add_argument("--speed", type=float, default=1.0, help="real time: sim s per wall s")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the mission)")
    ap.add_argument("--turbulence", default="none")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/sitl", help="folder for log, plots, summary")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="N",
                    help="run both processes SCHED_FIFO at priority N (0: normal scheduling)")
    ap.add_argument("--cpu-dma-latency", type=int, default=-1, metavar="US",
                    help="hold /dev/cpu_dma_latency at US microseconds during the run "
                         "(0: idle CPUs poll; -1: leave the system alone, the default)")
    ap.add_argument("--cpu", default="auto",
                    help="pin both processes to one CPU: auto (the idlest CPU, lockstep only), "
                         "none, or a CPU number")
    add_stats_argument(ap)
    a = ap.parse_args(argv)
    path = resolve_config(a.config, "flight")
    cfg = Section(load_yaml(path), path)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    affinity = _pin(a)
    qos_fd = _hold_dma_latency(a.cpu_dma_latency)
    rt_error = _set_rt_priority(a.rt_priority)
    if rt_error:
        print(f"flightsw sitl: {rt_error}; normal scheduling", file=sys.stderr)
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    proc, port = _start_server(a)
    wall0 = time.monotonic()
    try:
        hal = SitlHal(load_sitl_config(), port=port)
        # Build (and warm up) the flight software before connecting: in real
        # time the server starts stepping at our HELLO.
        app = FlightApp(hal, cfg, a.mission)
        app.warm_up()
        hal.connect()
        duration = a.duration if a.duration is not None else app.mission.duration_s + 5.0
        exe = Executive(hal, load_executive_config())
        app.bind(exe)
        hal.arm()
        gc.collect()
        gc.freeze()  # start-up objects out of the collector's way during the flight
        stats_path = a.stats_json or str(out / "executive_stats.json")
        stats = exe.run(duration_s=duration, stats_json=stats_path)
        # the executive disarms at the end of its run: that is the normal stop
        failsafe = (bool(hal.in_failsafe) and hal.failsafe_reason != "disarmed",
                    hal.failsafe_reason)
        hal.close()  # outputs to failsafe on the way out, as on any stop
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        if affinity is not None:
            os.sched_setaffinity(0, affinity)
        if qos_fd is not None:
            os.close(qos_fd)
        if a.rt_priority > 0 and not rt_error:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        gc.unfreeze()
    wall = time.monotonic() - wall0
    log = app.trimmed_log()
    np.savez_compressed(out / "flight_log.npz", **log)
    summary = summarise(log, app.af)
    summary.update({
        "mission": app.mission.name, "arch": app.arch, "mode": "realtime" if a.realtime
        else "lockstep", "wall_time_s": wall,
        "realtime_factor": summary["duration_s"] / wall if wall > 0 else 0.0,
        "executive": {k: stats[k] for k in ("ticks", "slips", "jitter_us", "wall_time_s",
                                            "sim_time_s") if k in stats},
        "hal": {"exchanges": hal.exchanges, "exchange_s": hal.exchange_s,
                "resends": hal.resends, "link_losses": hal.link_losses},
        "cpus": cpus,
        "rt_priority": a.rt_priority if not rt_error else 0,
        "cpu_dma_latency_us": a.cpu_dma_latency if qos_fd is not None else None,
        "failsafe_during_flight": failsafe[0],
        "failsafe_reason": failsafe[1] if failsafe[0] else None,
    })
    if not a.no_plots:
        try:
            from flightsw.plots import plot_flight

            summary["plots"] = plot_flight(log, out, "sitl", title=f"SITL: {app.mission.name}")
        except ImportError:
            summary["plots"] = "matplotlib not installed (pip install '.[plot]')"
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0 if not summary["failsafe_during_flight"] else 1
