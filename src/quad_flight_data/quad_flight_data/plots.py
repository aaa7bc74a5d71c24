"""PNG figures of a flight (``FlightLog``): from a bag of the suite (``quadplot BAG``) or from
``quadfly fly``. Figures whose data the flight lacks are not drawn (no ground truth on a real
flight, no pulses without the bridge)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .flight_log import FlightLog, mocap_gaps  # noqa: E402


def euler_deg(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (ZYX, world ENU / body FLU) [deg] from (w, x, y, z) rows."""
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.vstack([roll, pitch, yaw]).T)


def time_axis(axs) -> dict:
    """What a figure's time axes show, read back from its artists: the span of the data and the
    x of every vertical mark [s] (how a test checks that figures and summary share a time base)."""
    xs, marks = [], set()
    for ax in axs:
        for ln in ax.get_lines():
            x = np.asarray(ln.get_xdata(), dtype=float)
            if ln.get_gid() == "mark":
                marks.add(float(x[0]))
            elif len(x):
                xs.append((float(np.nanmin(x)), float(np.nanmax(x))))
    return {"t_min_s": min((a for a, _ in xs), default=None), "t_max_s": max((b for _, b in xs), default=None),
            "marks_s": sorted(marks)}


def figures(log: FlightLog, out: Path, phases: list[dict] | None = None, index: dict | None = None) -> list[Path]:
    """``phases``: mission phases (``start_s`` on the log's time axis) drawn as vertical lines, else the
    flight-state changes. ``index``, when given, receives ``time_axis`` of each figure by file name."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    marks = [p["start_s"] for p in (phases or [])] or [t for t, _ in log.states]
    what = "mission phases" if phases else "flight states"

    def finish(fig, axs, name: str, title: str) -> None:
        for ax in axs:
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8, ncol=4, loc="best")
            for t in marks:
                ax.axvline(t, color="0.8", lw=0.6, zorder=0, gid="mark")
        axs[0].set_title(title)
        axs[-1].set_xlabel(f"t [s] since {log.origin} (vertical lines: {what})")
        if index is not None:
            index[name] = time_axis(axs)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(out / name)

    path, ref = log.path, log.ref
    src = "ground truth" if len(log.odom) else "motion capture"
    if len(path):
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        ax.plot(path[:, 1], path[:, 2], path[:, 3], label=f"vehicle ({src})")
        if len(ref):
            ax.plot(ref[:, 1], ref[:, 2], ref[:, 3], "k--", lw=0.8, label="reference")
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
            axs[i].plot(path[:, 0], path[:, 1 + i], label=f"{n} ({src})")
            if len(log.odom) and len(log.mocap):
                axs[i].plot(log.mocap[:, 0], log.mocap[:, 1 + i], lw=0.6, alpha=0.7, label=f"{n} mocap")
            if len(ref):
                axs[i].plot(ref[:, 0], ref[:, 1 + i], "k--", lw=0.8, label=f"{n} ref")
            axs[i].set_ylabel(f"{n} [m]")
        finish(fig, axs, "position.png", "Position against the reference (world ENU)")

        fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        e = euler_deg(path[:, 4:8])
        for i, n in enumerate(("roll", "pitch", "yaw")):
            axs[0].plot(path[:, 0], e[:, i], label=n)
        for i, n in enumerate(("qw", "qx", "qy", "qz")):
            axs[1].plot(path[:, 0], path[:, 4 + i], label=n)
        axs[0].set_ylabel("Euler ZYX [deg]")
        axs[1].set_ylabel("q (ENU <- FLU)")
        finish(fig, axs, "attitude.png", f"Attitude ({src})")

    if len(log.cmd):
        fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for i, n in enumerate(("τx", "τy", "τz")):
            axs[0].plot(log.cmd[:, 0], log.cmd[:, 2 + i], label=n)
        axs[1].plot(log.cmd[:, 0], log.cmd[:, 1], "k", label="thrust")
        axs[0].set_ylabel("torque FLU [N·m]")
        axs[1].set_ylabel("thrust [N]")
        finish(fig, axs, "commands.png", "Commands (command_wrench, body FLU)")

    if len(log.s_q) or len(log.sigma):
        fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for i, n in enumerate("xyz"):
            if len(log.s_q):
                axs[0].plot(log.s_q[:, 0], log.s_q[:, 1 + i], label=f"S_q {n}")
            if len(log.sigma):
                axs[1].plot(log.sigma[:, 0], log.sigma[:, 1 + i], label=f"σ {n}")
        axs[0].set_ylabel("S_q (eq. 15)")
        axs[1].set_ylabel("σ (eq. 18)")
        finish(fig, axs, "sliding.png", "Sliding surface and its integral (paper body frame A)")

    if len(log.motors) or len(log.pulses):
        rows = [a for a in (log.motors, log.pulses) if len(a)]
        fig, axs = plt.subplots(len(rows), 1, figsize=(9, 3 + 2.5 * len(rows)), sharex=True, squeeze=False)
        axs = axs[:, 0]
        k = 0
        if len(log.motors):
            for i in range(1, log.motors.shape[1]):
                axs[k].plot(log.motors[:, 0], log.motors[:, i], label=f"motor {i}")
            axs[k].set_ylabel("motor thrust [N]")
            k += 1
        if len(log.pulses):
            for i in range(1, log.pulses.shape[1]):
                axs[k].plot(log.pulses[:, 0], log.pulses[:, i], label=f"motor {i}")
            axs[k].set_ylabel("pulse [µs]")
        finish(fig, list(axs), "motors.png", "Per-motor thrust and pulses")

    if len(log.link):
        fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        L = log.link
        axs[0].plot(L[:, 0], L[:, 1], label="bytes/s sent")
        axs[1].plot(L[:, 0], L[:, 2] * 100, label="utilisation")
        axs[2].plot(L[:, 0], L[:, 4], label="vehicle heartbeat age")
        axs[2].plot(L[:, 0], L[:, 3], label="frames lost from vehicle")
        axs[0].set_ylabel("B/s")
        axs[1].set_ylabel("%")
        axs[2].set_ylabel("s / frames")
        finish(fig, list(axs), "link.png", "Vehicle link health (bridge /diagnostics)")

    if len(log.mocap) > 2:
        fig, axs = plt.subplots(1, 1, figsize=(9, 3.5), squeeze=False)
        ax = axs[0, 0]
        dt = np.diff(log.mocap[:, 0]) * 1000
        ax.plot(log.mocap[1:, 0], dt, ".", ms=2, label="interval between poses")
        drop = mocap_gaps(dt / 1000)[1]
        if drop.any():
            ax.plot(log.mocap[1:, 0][drop], dt[drop], "rx", label=f"dropouts ({int(drop.sum())})")
        ax.set_ylabel("ms")
        rate = (len(log.mocap) - 1) / max(1e-9, log.mocap[-1, 0] - log.mocap[0, 0])
        finish(fig, [ax], "mocap.png", f"Motion capture: {rate:.1f} Hz mean")
    return files
