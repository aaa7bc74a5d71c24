"""PNG figures of a flight from what was recorded on the ROS graph (or offline)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _euler_deg(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (ZYX, world ENU / body FLU) from (w, x, y, z) rows."""
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.vstack([roll, pitch, yaw]).T)


def flight(rec: dict, out: Path, phases: list[dict]) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    odom = np.array(rec["odom"]) if rec["odom"] else np.zeros((0, 8))
    ref = np.array(rec["ref"]) if rec["ref"] else np.zeros((0, 4))
    cmd = np.array(rec["cmd"]) if rec["cmd"] else np.zeros((0, 5))
    mot = np.array(rec["motors"]) if rec["motors"] else np.zeros((0, 5))

    def shade(ax):
        for ph in phases:
            ax.axvline(ph["start_s"], color="0.8", lw=0.6)
        return ax

    def finish(fig, axs, path: Path) -> Path:
        """Grid, legend and phase lines on every axis, then save."""
        for ax in axs:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, ncol=4)
            shade(ax)
        axs[-1].set_xlabel("t [s]")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    if len(odom):
        ax.plot(odom[:, 1], odom[:, 2], odom[:, 3], label="vehicle (ground truth)")
    if len(ref):
        ax.plot(ref[:, 1], ref[:, 2], ref[:, 3], "k--", lw=0.8, label="controller reference")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    ax.set_title("Path (world ENU)")
    fig.tight_layout()
    fig.savefig(out / "path_3d.png", dpi=110)
    plt.close(fig)
    files.append(out / "path_3d.png")

    fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, n in enumerate("xyz"):
        if len(odom):
            axs[i].plot(odom[:, 0], odom[:, 1 + i], label=n)
        if len(ref):
            axs[i].plot(ref[:, 0], ref[:, 1 + i], "k--", lw=0.8, label=f"{n} ref")
        axs[i].set_ylabel(f"{n} [m]")
        axs[i].grid(alpha=0.3)
        axs[i].legend(fontsize=8, loc="best")
        shade(axs[i])
    axs[0].set_title("Position against the reference (vertical lines: mission phases)")
    axs[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "position.png", dpi=110)
    plt.close(fig)
    files.append(out / "position.png")

    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    if len(odom):
        e = _euler_deg(odom[:, 4:8])
        for i, n in enumerate(("roll", "pitch", "yaw")):
            axs[0].plot(odom[:, 0], e[:, i], label=n)
        for i, n in enumerate(("qw", "qx", "qy", "qz")):
            axs[1].plot(odom[:, 0], odom[:, 4 + i], label=n)
    axs[0].set_ylabel("Euler ZYX [deg]")
    axs[1].set_ylabel("q (ENU <- FLU)")
    axs[0].set_title("Attitude")
    files.append(finish(fig, axs, out / "attitude.png"))

    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    if len(cmd):
        for i, n in enumerate(("τx", "τy", "τz")):
            axs[0].plot(cmd[:, 0], cmd[:, 2 + i], label=n)
        axs[1].plot(cmd[:, 0], cmd[:, 1], "k", label="thrust command")
    if len(mot):
        for i in range(1, mot.shape[1]):
            axs[2].plot(mot[:, 0], mot[:, i], label=f"motor {i}")
    axs[0].set_ylabel("torque FLU [N·m]")
    axs[1].set_ylabel("thrust [N]")
    axs[2].set_ylabel("motor thrust [N]")
    axs[0].set_title("Commands (command_wrench) and motors")
    files.append(finish(fig, axs, out / "commands_motors.png"))
    return files
