"""Plots of a tlog: altitude, attitude, path and actuators against time (PNG).

Read with pymavlink (``mavutil.mavlink_connection``, the tlog reader); drawn
with matplotlib (the ``plot`` extra: ``pip install .[plot]``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from gcs_tools.link import UsageError
from gcs_tools.status import ACTUATORS

INSTALL_HINT = "plot needs matplotlib: pip install .[plot] (or pip install matplotlib)"
KINDS = ("ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "VFR_HUD", "SERVO_OUTPUT_RAW",
         "NAV_CONTROLLER_OUTPUT")


class MissingMatplotlib(Exception):
    """matplotlib is not installed (the ``plot`` extra)."""


def read_series(path: str) -> dict[str, dict[str, list[float]]]:
    """Columns per message type from a tlog: ``{"ATTITUDE": {"t": [...], "roll": [...]}, ...}``.

    ``t`` is seconds since the first message in the file. Only messages of the
    first autopilot system heard are kept (not our own GCS messages).

    Raises
    ------
    UsageError
        for a missing file or one without MAVLink messages.
    """
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    if not Path(path).is_file():
        raise UsageError(f"{path}: no such file")
    try:
        conn = mavutil.mavlink_connection(path, robust_parsing=True)
    except Exception as exc:  # pymavlink raises plain exceptions on unreadable files
        raise UsageError(f"{path}: cannot read as a tlog ({exc})") from None
    series: dict[str, dict[str, list[float]]] = {}
    t0 = None
    vehicle = None
    total = 0
    try:
        while True:
            m = conn.recv_match(blocking=False)
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                continue
            total += 1
            stamp = getattr(m, "_timestamp", 0.0)
            t0 = stamp if t0 is None else t0
            if vehicle is None and m.get_type() == "HEARTBEAT" and m.type != 6:  # MAV_TYPE_GCS
                vehicle = m.get_srcSystem()
            kind = m.get_type()
            if kind not in KINDS or (vehicle is not None and m.get_srcSystem() != vehicle):
                continue
            cols = series.setdefault(kind, {"t": []})
            cols["t"].append(stamp - t0)
            for name in m.get_fieldnames():
                v = getattr(m, name)
                if isinstance(v, int | float):
                    cols.setdefault(name, []).append(float(v))
    finally:
        conn.close()
    if total == 0:
        raise UsageError(f"{path}: no MAVLink messages (not a tlog?)")
    return series


def plot_tlog(path: str, out_dir: str) -> list[str]:
    """Write altitude.png, attitude.png, path.png, actuators.png (those with data).

    Returns the files written.

    Raises
    ------
    MissingMatplotlib
        without matplotlib.
    UsageError
        for an unreadable tlog or one with none of the plotted messages.
    """
    series = read_series(path)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise MissingMatplotlib(INSTALL_HINT) from None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    title = Path(path).name

    def save(fig, name: str) -> None:
        fig.suptitle(f"{title}: {name}")
        fig.tight_layout()
        f = out / f"{name}.png"
        fig.savefig(f, dpi=100)
        plt.close(fig)
        written.append(str(f))

    gpos, hud, nav = (series.get(k) for k in ("GLOBAL_POSITION_INT", "VFR_HUD",
                                             "NAV_CONTROLLER_OUTPUT"))
    if gpos or hud:
        rows = 2 if nav else 1
        fig, axes = plt.subplots(rows, 1, figsize=(9, 3.2 * rows), sharex=True, squeeze=False)
        ax = axes[0][0]
        if gpos:
            ax.plot(gpos["t"], [a * 1e-3 for a in gpos["alt"]], label="GLOBAL_POSITION_INT alt")
        if hud:
            ax.plot(hud["t"], hud["alt"], "--", label="VFR_HUD alt")
        ax.set_ylabel("altitude AMSL [m]")
        ax.legend(loc="best")
        ax.grid(True)
        if nav:
            axes[1][0].plot(nav["t"], nav["alt_error"])
            axes[1][0].set_ylabel("altitude error [m]")
            axes[1][0].grid(True)
        axes[-1][0].set_xlabel("time [s]")
        save(fig, "altitude")
    att = series.get("ATTITUDE")
    if att:
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        for ax, name in zip(axes, ("roll", "pitch", "yaw"), strict=True):
            ax.plot(att["t"], [math.degrees(v) for v in att[name]])
            ax.set_ylabel(f"{name} [deg]")
            ax.grid(True)
        axes[-1].set_xlabel("time [s]")
        save(fig, "attitude")
    local = series.get("LOCAL_POSITION_NED")
    if local or gpos:
        fig, ax = plt.subplots(figsize=(7, 7))
        if local:
            ax.plot(local["y"], local["x"])
            ax.set_xlabel("east [m]")
            ax.set_ylabel("north [m]")
        else:
            ax.plot([v * 1e-7 for v in gpos["lon"]], [v * 1e-7 for v in gpos["lat"]])
            ax.set_xlabel("longitude [deg]")
            ax.set_ylabel("latitude [deg]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True)
        save(fig, "path")
    servo = series.get("SERVO_OUTPUT_RAW")
    if servo:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        for i, name in enumerate(ACTUATORS, start=1):
            ax.plot(servo["t"], servo[f"servo{i}_raw"], label=f"servo{i}: {name}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("PWM [us]")
        ax.legend(loc="best")
        ax.grid(True)
        save(fig, "actuators")
    if not written:
        raise UsageError(f"{path}: none of {', '.join(KINDS[:5])} in the log: nothing to plot")
    return written
