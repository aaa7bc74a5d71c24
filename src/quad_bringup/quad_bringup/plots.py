"""PNG figures of closed-loop runs (matplotlib, no display needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .offline import Trace  # noqa: E402

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def position(tr: Trace, path: Path, title: str) -> Path:
    """x, y, z (world ENU) against their references (paper Fig. 2 / Fig. 5)."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, (ax, name) in enumerate(zip(axs, ("x", "y", "z (height)"))):
        ax.plot(tr.t_s, tr.pos_enu_m[:, i], color=COLORS[i], label=name)
        ax.plot(tr.t_s, tr.ref_pos_enu_m[:, i], "k--", lw=0.9, label=f"{name.split()[0]} ref")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("t [s]")
    axs[0].set_title(title)
    return _save(fig, path)


def quaternion(tr: Trace, path: Path, title: str, zoom: tuple[float, float] | None = None) -> Path:
    """Attitude quaternion q_IA (paper frames) (paper Fig. 3 / Fig. 6); optional zoom window."""
    rows = 2
    fig, axs = plt.subplots(rows, 1, figsize=(8, 6))
    for i, lab in enumerate(("q0", "q1", "q2", "q3")):
        axs[0].plot(tr.t_s, tr.q_ia[:, i], color=COLORS[i], label=lab)
    axs[0].set_title(title)
    axs[0].set_ylabel("q_IA")
    axs[0].legend(loc="best", fontsize=8, ncol=4)
    axs[0].grid(alpha=0.3)
    if zoom is None:
        for i, lab in enumerate(("q1", "q2", "q3"), start=1):
            axs[1].plot(tr.t_s, tr.q_ia[:, i], color=COLORS[i], label=lab)
        axs[1].set_title("vector part (zoom; q0 stays near 1)")
    else:
        m = (tr.t_s >= zoom[0]) & (tr.t_s <= zoom[1])
        for i, lab in enumerate(("q0", "q1", "q2", "q3")):
            axs[1].plot(tr.t_s[m], tr.q_ia[m, i], color=COLORS[i], label=lab)
            axs[1].plot(tr.t_s[m], tr.q_id[m, i], color=COLORS[i], ls=":", lw=0.9)
        axs[1].set_title(f"zoom {zoom[0]:g}-{zoom[1]:g} s (dotted: desired q_d)")
    axs[1].set_xlabel("t [s]")
    axs[1].legend(loc="best", fontsize=8, ncol=4)
    axs[1].grid(alpha=0.3)
    return _save(fig, path)


def torque_thrust(tr: Trace, path: Path, title: str) -> Path:
    """τ = τ_a + τ_p in body A (FRD), its two parts, and the thrust (paper Fig. 4)."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i, lab in enumerate(("τ1 (roll)", "τ2 (pitch)", "τ3 (yaw)")):
        axs[0].plot(tr.t_s, tr.torque_a_nm[:, i], color=COLORS[i], label=lab)
        axs[1].plot(tr.t_s, tr.tau_p_nm[:, i], color=COLORS[i], label=f"τ_p{i + 1}")
        axs[1].plot(tr.t_s, tr.tau_a_nm[:, i], color=COLORS[i], ls="--", label=f"τ_a{i + 1}")
    axs[0].set_ylabel("τ [N·m]")
    axs[0].set_title(title)
    axs[1].set_ylabel("parts [N·m]")
    axs[2].plot(tr.t_s, tr.thrust_n, color="k", label="T (eq. 44)")
    axs[2].set_ylabel("thrust [N]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8, ncol=3)
    return _save(fig, path)


def sliding_surface(tr: Trace, path: Path, title: str, zoom: tuple[float, float] | None = None) -> Path:
    """S_q (eq. 13) and σ (eq. 12) (paper Fig. 7)."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 8))
    for i in range(3):
        axs[0].plot(tr.t_s, tr.s_q[:, i], color=COLORS[i], label=f"S_q{i + 1}")
        axs[2].plot(tr.t_s, tr.sigma_s[:, i], color=COLORS[i], label=f"σ{i + 1}")
    axs[0].set_title(title)
    axs[0].set_ylabel("S_q [rad/s]")
    if zoom is not None:
        m = (tr.t_s >= zoom[0]) & (tr.t_s <= zoom[1])
        for i in range(3):
            axs[1].plot(tr.t_s[m], tr.s_q[m, i], color=COLORS[i], label=f"S_q{i + 1}")
        axs[1].set_title(f"S_q, zoom {zoom[0]:g}-{zoom[1]:g} s")
    else:
        axs[1].plot(tr.t_s, tr.attitude_error_deg, "k", label="angle of q_e")
        axs[1].set_title("attitude error [deg]")
    axs[2].set_ylabel("σ [s]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8, ncol=3)
    return _save(fig, path)
