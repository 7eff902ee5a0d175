"""A MAVSDK session with the SRC, written as a new MAVSDK user would write it.

Fly the SITL with its ground link (the vehicle sends to 127.0.0.1:14540, where
API clients such as MAVSDK listen, by default)::

    python -m flightsw sitl --realtime --duration 600
    python examples/mavsdk_session.py                   # in a second terminal

Steps, each printed as one ``[ OK ]`` or ``[FAIL]`` line, the exit status 1 if
any failed (2 for a bad argument):

 1. ``discover``   wait for an autopilot heartbeat; its autopilot and vehicle type
 2. ``telemetry``  flight mode, in air, position, attitude, home
 3. ``params``     download all parameters (count), get one, set it, read it back,
                   set it back
 4. ``upload``     the mission YAML turned into MISSION_ITEM_INTs
                   (:func:`src_common.mission_items.mission_to_items` about the
                   vehicle's home) and uploaded with ``mission_raw``
 5. ``download``   downloaded and compared item by item (float32 fields as on the wire)
 6. ``arm``        ``action.arm()``, then ``telemetry.armed()`` is True
 7. ``start``      ``mission_raw.start_mission()`` and the flight mode becomes MISSION
 8. ``progress``   ``mission_raw.mission_progress`` advances past the item it first reports
 9. ``pause``      ``mission_raw.pause_mission()`` and the flight mode becomes HOLD

Every wait has a timeout and says what it was waiting for. Requires
``pip install mavsdk==4.1.0`` (the native binding: no mavsdk_server, no gRPC;
``from mavsdk.asyncio import ...``).
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import contextlib
import math
import sys
import threading
from collections.abc import AsyncIterator, Awaitable, Callable, Coroutine
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml
from mavsdk import LogLevel, log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from src_common.mission_items import Home, MissionItem, MissionItemError, mission_to_items

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CONNECT = "udpin://0.0.0.0:14540"
DEFAULT_MISSION = "config/missions/default.yaml"
DEFAULT_PARAM = "GC_CLIMB_RATE"

T = TypeVar("T")


@dataclass
class Timeouts:
    """Wall-clock seconds each kind of wait may take."""

    discover_s: float = 30.0    # first autopilot heartbeat
    telemetry_s: float = 10.0   # the first message of a telemetry stream
    params_s: float = 20.0      # full parameter download, one get or set
    mission_s: float = 20.0     # mission upload or download
    command_s: float = 10.0     # arm, mode change (MAVSDK retries inside)
    mode_s: float = 15.0        # the heartbeat showing the new mode or armed state
    progress_s: float = 60.0    # mission progress advancing


@dataclass
class StepResult:
    """One step's outcome: ``ok``, a one-line ``detail`` and what it measured."""

    name: str
    ok: bool
    detail: str
    value: dict[str, Any] = field(default_factory=dict)

    def line(self) -> str:
        return f"[{' OK ' if self.ok else 'FAIL'}] {self.name:<9} {self.detail}"


class StepFailed(Exception):
    """A step's check failed; the message says what was expected and seen."""


async def within(aw: Awaitable[T], timeout_s: float, what: str) -> T:
    """``await aw`` for at most ``timeout_s``; StepFailed naming ``what`` otherwise."""
    try:
        return await asyncio.wait_for(aw, timeout_s)
    except asyncio.TimeoutError:
        raise StepFailed(f"no answer within {timeout_s:g} s ({what})") from None


async def first_matching(stream: AsyncIterator[T], timeout_s: float, what: str,
                         accept: Callable[[T], bool] = lambda _v: True) -> T:
    """The first value of a MAVSDK subscription that ``accept`` takes, within ``timeout_s``."""
    async def take() -> T:
        async with contextlib.aclosing(stream) as values:
            async for v in values:
                if accept(v):
                    return v
        raise StepFailed(f"the stream ended ({what})")
    return await within(take(), timeout_s, what)


class DaemonExecutor(concurrent.futures.ThreadPoolExecutor):
    """Runs each blocking MAVSDK call on a daemon thread of its own.

    MAVSDK's asyncio wrapper runs its blocking calls in the loop's default
    executor, and a timeout here cannot stop them. Some never return when the
    vehicle goes away mid-request (MAVSDK 4.1.0's ``get_param_float``, seen),
    and the default executor's threads are joined when the loop and the
    interpreter end: the program would hang after printing its result. Daemon
    threads are not waited for.
    """

    def submit(self, fn, /, *args, **kwargs):  # noqa: D102
        fut: concurrent.futures.Future = concurrent.futures.Future()

        def work() -> None:
            if not fut.set_running_or_notify_cancel():
                return
            try:
                fut.set_result(fn(*args, **kwargs))
            except BaseException as exc:  # handed to the awaiting coroutine
                fut.set_exception(exc)

        threading.Thread(target=work, name="mavsdk-call", daemon=True).start()
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:  # noqa: D102
        return None


@dataclass
class Session:
    """A connected vehicle and the MAVSDK plugins of this session."""

    mavsdk: Mavsdk
    system: System
    telemetry: TelemetryAsync
    action: ActionAsync
    param: ParamAsync
    mission: MissionRawAsync
    timeouts: Timeouts

    def close(self) -> None:
        self.mavsdk.destroy()


# ----------------------------------------------------------------- steps

async def connect(url: str, timeouts: Timeouts) -> tuple[Session | None, StepResult]:
    """Open ``url`` (e.g. ``udpin://0.0.0.0:14540``) and wait for an autopilot."""
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(url)
    except MavsdkError as exc:
        mavsdk.destroy()
        return None, StepResult("discover", False, f"cannot open {url}: {exc}")
    system = await mavsdk.first_autopilot(timeout_s=timeouts.discover_s)
    if system is None:
        mavsdk.destroy()
        return None, StepResult("discover", False,
                                f"no autopilot heartbeat on {url} within "
                                f"{timeouts.discover_s:g} s (is the vehicle sending there?)")
    s = Session(mavsdk, system, TelemetryAsync(system), ActionAsync(system),
                ParamAsync(system), MissionRawAsync(system), timeouts)
    value = {"system_id": await system.get_system_id(),
             "autopilot": (await system.autopilot_type()).name,
             "vehicle": (await system.vehicle_type()).name}
    return s, StepResult("discover", True,
                         f"system {value['system_id']}: autopilot {value['autopilot']}, "
                         f"vehicle {value['vehicle']}", value)


async def read_telemetry(s: Session) -> StepResult:
    """Flight mode (HEARTBEAT), in air (EXTENDED_SYS_STATE), position
    (GLOBAL_POSITION_INT), attitude (ATTITUDE) and home (HOME_POSITION)."""
    t, to = s.telemetry, s.timeouts.telemetry_s
    mode = await first_matching(t.subscribe_flight_mode(), to, "HEARTBEAT flight mode")
    in_air = await first_matching(t.subscribe_in_air(), to, "EXTENDED_SYS_STATE in air")
    pos = await first_matching(t.subscribe_position(), to, "GLOBAL_POSITION_INT position")
    att = await first_matching(t.subscribe_attitude_euler(), to, "ATTITUDE attitude")
    home = await first_matching(t.subscribe_home(), to, "HOME_POSITION home")
    value = {"flight_mode": mode.name, "in_air": bool(in_air),
             "lat_deg": pos.latitude_deg, "lon_deg": pos.longitude_deg,
             "abs_alt_m": pos.absolute_altitude_m, "rel_alt_m": pos.relative_altitude_m,
             "roll_deg": att.roll_deg, "pitch_deg": att.pitch_deg, "yaw_deg": att.yaw_deg,
             "home": Home(home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)}
    return StepResult(
        "telemetry", True,
        f"mode {mode.name}, in air {bool(in_air)}, {pos.latitude_deg:.6f} "
        f"{pos.longitude_deg:.6f} {pos.relative_altitude_m:.1f} m rel, "
        f"roll {att.roll_deg:.1f} pitch {att.pitch_deg:.1f} yaw {att.yaw_deg:.1f} deg, "
        f"home {home.latitude_deg:.6f} {home.longitude_deg:.6f} "
        f"{home.absolute_altitude_m:.1f} m", value)


async def exercise_param(s: Session, name: str, new_value: float | None = None) -> StepResult:
    """All parameters (count); ``name`` read, set (to ``new_value``, default 1.25
    times its value), read back, and set back to what it was."""
    p, to = s.param, s.timeouts.params_s
    allp = await within(p.get_all_params(), to, "PARAM_REQUEST_LIST")
    count = len(allp.float_params) + len(allp.int_params) + len(allp.custom_params)
    if count == 0:  # MAVSDK answers a parameter download that timed out with no parameters
        raise StepFailed("no parameters received (PARAM_REQUEST_LIST)")
    before = await within(p.get_param_float(name), to, f"PARAM_REQUEST_READ {name}")
    listed = {q.name: q.value for q in allp.float_params}
    if name in listed and np.float32(listed[name]) != np.float32(before):
        raise StepFailed(f"{name}: the list says {listed[name]}, a read says {before}")
    target = float(new_value) if new_value is not None else (before * 1.25 if before else 1.0)
    await within(p.set_param_float(name, target), to, f"PARAM_SET {name}")
    back = await within(p.get_param_float(name), to, f"PARAM_REQUEST_READ {name}")
    if np.float32(back) != np.float32(target):
        raise StepFailed(f"{name}: set {target}, read back {back}")
    await within(p.set_param_float(name, before), to, f"PARAM_SET {name} (restore)")
    restored = await within(p.get_param_float(name), to, f"PARAM_REQUEST_READ {name}")
    if np.float32(restored) != np.float32(before):
        raise StepFailed(f"{name}: restored to {before}, read back {restored}")
    value = {"count": count, "names": sorted(q.name for q in allp.float_params)
             + sorted(q.name for q in allp.int_params),
             "name": name, "before": before, "set": target, "read_back": back,
             "restored": restored}
    return StepResult("params", True,
                      f"{count} parameters; {name} {before:g} -> set {target:g}, read back "
                      f"{back:g}, restored {restored:g}", value)


def to_raw(items: list[MissionItem]) -> list[RawItem]:
    """``src_common`` mission items as MAVSDK ``mission_raw`` items (the same fields)."""
    return [RawItem(it.seq, it.frame, it.command, it.current, it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                    it.mission_type) for it in items]


_EXACT = ("seq", "frame", "command", "autocontinue", "x", "y", "mission_type")
_FLOAT32 = ("param1", "param2", "param3", "param4", "z")


def item_differences(sent: list[RawItem], got: list[RawItem]) -> list[str]:
    """What differs between two item lists (float fields compared as float32, NaN = NaN).

    ``current`` is not compared: the vehicle marks the item it is at, which is
    not necessarily the one the upload marked.
    """
    if len(sent) != len(got):
        return [f"{len(sent)} items sent, {len(got)} received"]
    out = []
    for a, b in zip(sent, got, strict=True):
        for f in _EXACT:
            if int(getattr(a, f)) != int(getattr(b, f)):
                out.append(f"item {a.seq} {f}: sent {getattr(a, f)}, got {getattr(b, f)}")
        for f in _FLOAT32:
            x, y = np.float32(getattr(a, f)), np.float32(getattr(b, f))
            if not (x == y or (math.isnan(x) and math.isnan(y))):
                out.append(f"item {a.seq} {f}: sent {float(x)!r}, got {float(y)!r}")
    return out


async def upload(s: Session, items: list[RawItem]) -> StepResult:
    """``mission_raw.upload_mission`` (MISSION_COUNT, MISSION_REQUEST_INT, MISSION_ACK)."""
    await within(s.mission.upload_mission(items), s.timeouts.mission_s, "mission upload")
    return StepResult("upload", True, f"{len(items)} items uploaded", {"count": len(items)})


async def download(s: Session, sent: list[RawItem]) -> StepResult:
    """``mission_raw.download_mission``, compared with what was sent."""
    got = await within(s.mission.download_mission(), s.timeouts.mission_s, "mission download")
    diffs = item_differences(sent, got)
    if diffs:
        more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
        raise StepFailed("; ".join(diffs[:3]) + more)
    return StepResult("download", True, f"{len(got)} items, identical to the upload",
                      {"items": got})


async def wait_mode(s: Session, mode: FlightMode, what: str) -> FlightMode:
    """The flight mode once the heartbeat shows ``mode`` (StepFailed after ``mode_s``)."""
    return await first_matching(s.telemetry.subscribe_flight_mode(), s.timeouts.mode_s,
                                f"{what}: heartbeat in {mode.name}", lambda m: m == mode)


async def arm(s: Session) -> StepResult:
    """``action.arm()`` (COMMAND_LONG COMPONENT_ARM_DISARM) and the heartbeat says armed."""
    await within(s.action.arm(), s.timeouts.command_s, "COMMAND_ACK of arm")
    await first_matching(s.telemetry.subscribe_armed(), s.timeouts.mode_s,
                         "heartbeat with SAFETY_ARMED", bool)
    mode = await within(s.telemetry.flight_mode(), s.timeouts.telemetry_s, "flight mode")
    return StepResult("arm", True, f"armed (flight mode {mode.name})", {"mode": mode.name})


async def start(s: Session) -> StepResult:
    """``mission_raw.start_mission()`` (DO_SET_MODE AUTO.MISSION), then mode MISSION."""
    await within(s.mission.start_mission(), s.timeouts.command_s,
                 "COMMAND_ACK of DO_SET_MODE mission")
    await wait_mode(s, FlightMode.MISSION, "start")
    return StepResult("start", True, "flight mode MISSION")


async def watch_progress(s: Session, total: int) -> StepResult:
    """``mission_raw`` progress (MISSION_CURRENT, MISSION_ITEM_REACHED) advances."""
    seen: list[tuple[int, int]] = []

    def advanced(p: Any) -> bool:
        seen.append((p.current, p.total))
        print(f"           progress {p.current}/{p.total}", flush=True)
        return p.current >= 0 and p.current > seen[0][0] >= 0

    try:
        await first_matching(s.mission.subscribe_mission_progress(), s.timeouts.progress_s,
                             "mission progress advancing", advanced)
    except StepFailed as exc:
        raise StepFailed(f"{exc}; seen {seen or 'nothing'}") from None
    if seen[-1][1] != total:
        raise StepFailed(f"progress total {seen[-1][1]}, uploaded {total}")
    return StepResult("progress", True,
                      " -> ".join(f"{c}/{n}" for c, n in seen), {"seen": seen})


async def pause(s: Session) -> StepResult:
    """``mission_raw.pause_mission()`` (DO_SET_MODE AUTO.LOITER), then mode HOLD."""
    await within(s.mission.pause_mission(), s.timeouts.command_s,
                 "COMMAND_ACK of DO_SET_MODE hold")
    await wait_mode(s, FlightMode.HOLD, "pause")
    in_air = await within(s.telemetry.in_air(), s.timeouts.telemetry_s, "in air")
    return StepResult("pause", True, f"flight mode HOLD, in air {bool(in_air)}",
                      {"in_air": bool(in_air)})


# ----------------------------------------------------------------- session

def load_mission(path: str | Path) -> dict:
    """A mission YAML (``config/missions`` format); ValueError with one line if unusable."""
    p = Path(path)
    if not p.is_file() and not p.is_absolute() and (REPO / p).is_file():
        p = REPO / p
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ValueError(f"--mission {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"--mission {path}: not YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"--mission {path}: expected a mapping with start and legs")
    return data


async def guarded(name: str, step: Coroutine[Any, Any, StepResult], s: Session) -> StepResult:
    """Run one step; a failed check, a timeout or a MAVSDK error is its FAIL line
    (which says so when the vehicle's heartbeat is gone too); not run at all
    once the heartbeat is gone."""
    if not await s.system.is_connected():
        step.close()  # a coroutine never started
        return StepResult(name, False, "not run (the vehicle's heartbeat is gone)")
    try:
        return await step
    except (StepFailed, MavsdkError, MissionItemError) as exc:
        why = str(exc) if isinstance(exc, StepFailed) else f"{type(exc).__name__}: {exc}"
        if not await s.system.is_connected():
            why += "; the vehicle's heartbeat is gone"
        return StepResult(name, False, why)


async def run_session(url: str, mission: dict, param: str = DEFAULT_PARAM,
                      param_value: float | None = None, timeouts: Timeouts | None = None,
                      say: Callable[[str], None] = print) -> list[StepResult]:
    """The whole session against the vehicle at ``url``; one result per step, in order.

    A step whose prerequisite failed is reported as failed ("not run") rather
    than tried.
    """
    timeouts = timeouts or Timeouts()
    asyncio.get_running_loop().set_default_executor(DaemonExecutor(max_workers=1))
    results: list[StepResult] = []

    def record(r: StepResult) -> StepResult:
        results.append(r)
        say(r.line())
        return r

    def skipped(*names: str, why: str) -> None:
        for n in names:
            record(StepResult(n, False, f"not run ({why})"))

    say(f"connecting to {url} ...")
    s, r = await connect(url, timeouts)
    record(r)
    if s is None:
        skipped("telemetry", "params", "upload", "download", "arm", "start", "progress",
                "pause", why="no vehicle")
        return results
    try:
        tel = record(await guarded("telemetry", read_telemetry(s), s))
        record(await guarded("params", exercise_param(s, param, param_value), s))
        sent: list[RawItem] = []
        if tel.ok:
            try:
                sent = to_raw(mission_to_items(mission, tel.value["home"]))
            except MissionItemError as exc:
                record(StepResult("upload", False, f"mission: {exc}"))
            else:
                record(await guarded("upload", upload(s, sent), s))
        else:
            skipped("upload", why="no home position")
        uploaded = any(r.name == "upload" and r.ok for r in results)
        if uploaded:
            record(await guarded("download", download(s, sent), s))
        else:
            skipped("download", why="no upload")
        armed = record(await guarded("arm", arm(s), s))
        if armed.ok and uploaded:
            started = record(await guarded("start", start(s), s))
        else:
            started = None
            skipped("start", why="not armed or no mission")
        if started is not None and started.ok:
            record(await guarded("progress", watch_progress(s, len(sent)), s))
            record(await guarded("pause", pause(s), s))
        else:
            skipped("progress", "pause", why="mission not started")
    finally:
        s.close()
    return results


def _quiet_mavsdk(verbose: bool) -> None:
    """MAVSDK's own log: warnings and errors only unless ``verbose``."""
    def handler(level: LogLevel, message: str, file: str | None, line: int) -> bool:
        if verbose or level >= LogLevel.WARN:
            print(f"mavsdk {level.name.lower()}: {message}", file=sys.stderr, flush=True)
        return True
    log_subscribe(handler)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python examples/mavsdk_session.py",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default=DEFAULT_CONNECT, metavar="URL",
                    help=f"MAVSDK connection URL (default {DEFAULT_CONNECT}: where the "
                         "SITL sends to API clients)")
    ap.add_argument("--mission", default=DEFAULT_MISSION, metavar="FILE",
                    help=f"mission YAML to upload (default {DEFAULT_MISSION})")
    ap.add_argument("--param", default=DEFAULT_PARAM, metavar="NAME",
                    help=f"REAL32 parameter to get, set and restore (default {DEFAULT_PARAM})")
    ap.add_argument("--param-value", type=float, default=None, metavar="X",
                    help="value to set it to (default 1.25 times its value)")
    ap.add_argument("--discover-timeout", type=float, default=Timeouts.discover_s, metavar="S",
                    help="seconds to wait for the vehicle (default %(default)s)")
    ap.add_argument("--progress-timeout", type=float, default=Timeouts.progress_s,
                    metavar="S", help="seconds to wait for the mission to advance "
                                      "(default %(default)s)")
    ap.add_argument("--verbose", action="store_true", help="MAVSDK's info and debug log too")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    for flag, v in (("--discover-timeout", a.discover_timeout),
                    ("--progress-timeout", a.progress_timeout)):
        if not (v > 0 and math.isfinite(v)):
            print(f"mavsdk_session: {flag} {v}: must be a positive number of seconds",
                  file=sys.stderr)
            return 2
    try:
        mission = load_mission(a.mission)
    except ValueError as exc:
        print(f"mavsdk_session: {exc}", file=sys.stderr)
        return 2
    _quiet_mavsdk(a.verbose)
    timeouts = Timeouts(discover_s=a.discover_timeout, progress_s=a.progress_timeout)
    try:
        results = asyncio.run(run_session(a.connect, mission, a.param, a.param_value,
                                          timeouts))
    except KeyboardInterrupt:
        print("mavsdk_session: interrupted", file=sys.stderr)
        return 130
    bad = [r.name for r in results if not r.ok]
    print(f"result: {len(results) - len(bad)}/{len(results)} steps ok"
          + (f"; failed: {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
