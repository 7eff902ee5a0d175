"""Figures like the thesis' (altitude and error, pitch, thrust, path, Euler angles)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _save(plt, fig, path: Path, title: str) -> str:
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def plot_flight(log: dict, out_dir: str | Path, stem: str, title: str = "") -> list[str]:
    """Write the flight's figures as PNG into ``out_dir``; returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = log["t"]
    x = log["x"]
    ref = log["ref"]
    d = 180.0 / np.pi
    files = []

    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax[0].plot(t, -x[:, 2], label="altitude")
    ax[0].plot(t, -ref[:, 2], "--", label="reference")
    ax[0].set_ylabel("altitude (m)")
    ax[0].legend()
    ax[1].plot(t, -(x[:, 2] - ref[:, 2]))
    ax[1].set_ylabel("altitude error (m)")
    ax[2].plot(t, x[:, 7] * d, label="pitch")
    ax[2].plot(t, ref[:, 7] * d, "--", label="reference")
    ax[2].set_ylabel("pitch (deg)")
    ax[2].legend()
    ax[3].plot(t, log["thrust"])
    ax[3].set_ylabel("thrust (N)")
    ax[3].set_xlabel("time (s)")
    files.append(_save(plt, fig, out / f"{stem}-longitudinal.png", title))

    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    ax[0].plot(x[:, 1], x[:, 0], label="flown")
    ax[0].plot(ref[:, 1], ref[:, 0], "--", label="reference")
    ax[0].set_xlabel("east (m)")
    ax[0].set_ylabel("north (m)")
    ax[0].axis("equal")
    ax[0].legend()
    ax[1].plot(t, np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1]))
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("horizontal path error (m)")
    files.append(_save(plt, fig, out / f"{stem}-path.png", title))

    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    for i, (name, j) in enumerate((("roll", 6), ("pitch", 7), ("yaw", 8))):
        ax[i].plot(t, x[:, j] * d, label=name)
        ax[i].plot(t, ref[:, j] * d, "--", label="reference")
        ax[i].set_ylabel(f"{name} (deg)")
    s = log["surfaces"] * d
    for j, name in enumerate(("rudder", "elevon L", "elevon R", "flap")):
        ax[3].plot(t, s[:, j], label=name)
    ax[3].set_ylabel("surfaces (deg)")
    ax[3].set_xlabel("time (s)")
    ax[3].legend()
    files.append(_save(plt, fig, out / f"{stem}-attitude.png", title))
    return files
