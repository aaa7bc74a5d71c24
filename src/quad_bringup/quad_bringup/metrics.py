"""Figures of merit computed from a ``Trace``; definitions are stated once, here."""
from __future__ import annotations

import numpy as np

from .offline import Trace

AXES = ("x", "y", "z")


def step_metrics(t_s: np.ndarray, y: np.ndarray, y0: float, target: float, band: float = 0.02) -> dict:
    """Step response of one coordinate from ``y0`` to ``target``.

    * ``final_error_m``: |y - target| at the last sample;
    * ``overshoot_pct``: largest excursion beyond the target, in the direction of the step, as % of
      the step (0 when it never passes the target);
    * ``settling_time_2pct_s``: the time at which the error last leaves the band of ``band``·|step|
      around the target (0 when it never leaves it).
    """
    step = target - y0
    err = y - target
    if step == 0.0:
        return {"final_error_m": float(abs(err[-1])), "overshoot_pct": 0.0, "settling_time_2pct_s": 0.0}
    beyond = np.max(err * np.sign(step))
    outside = np.nonzero(np.abs(err) > band * abs(step))[0]
    settle = float(t_s[min(outside[-1] + 1, len(t_s) - 1)]) if len(outside) else 0.0
    return {"final_error_m": float(abs(err[-1])),
            "overshoot_pct": float(max(0.0, beyond) / abs(step) * 100.0),
            "settling_time_2pct_s": settle}


def regulation_metrics(tr: Trace, target_enu: tuple[float, float, float]) -> dict:
    out: dict = {}
    for i, a in enumerate(AXES):
        out[a] = step_metrics(tr.t_s, tr.pos_enu_m[:, i], float(tr.pos_enu_m[0, i]), target_enu[i])
    out["max_tilt_deg"] = float(tr.tilt_deg.max())
    out["max_abs_torque_Nm"] = float(np.abs(tr.torque_a_nm).max())
    out["thrust_min_N"] = float(tr.thrust_n.min())
    out["thrust_max_N"] = float(tr.thrust_n.max())
    out["duration_s"] = float(tr.t_s[-1])
    return out


def count_flips(q0: np.ndarray, threshold: float = 0.9) -> int:
    """Full loops: each loop takes q0 from about +1 to about -1 or back (2π turns q into -q)."""
    state = 0
    flips = 0
    for v in q0:
        s = 1 if v >= threshold else (-1 if v <= -threshold else 0)
        if s != 0:
            if state != 0 and s != state:
                flips += 1
            state = s
    return flips


def loop_metrics(tr: Trace, loop_start_s: float, loop_end_s: float, recover_height_m: float,
                 level_tol_deg: float = 5.0, height_tol_m: float = 0.1, final_window_s: float = 2.0) -> dict:
    """Sec. III-C: did it loop, how much height did it lose, did it come back to level at the
    recovery height? ``recovered`` = over the last ``final_window_s``: tilt < ``level_tol_deg`` and
    |height - recovery height| < ``height_tol_m``."""
    t = tr.t_s
    during = (t >= loop_start_s) & (t < loop_end_s)
    after = t >= loop_start_s
    h = tr.pos_enu_m[:, 2]
    h_start = float(np.interp(loop_start_s, t, h))
    final = t >= t[-1] - final_window_s
    recovered = bool(np.all(tr.tilt_deg[final] < level_tol_deg)
                     and np.all(np.abs(h[final] - recover_height_m) < height_tol_m))
    return {
        "loops_completed": count_flips(tr.q_ia[after, 0]),
        "min_q0": float(tr.q_ia[after, 0].min()),
        "altitude_lost_m": float(h_start - h[after].min()),
        "min_height_m": float(h[after].min()),
        "max_attitude_error_deg": float(tr.attitude_error_deg[during].max()),
        "max_abs_torque_Nm": float(np.abs(tr.torque_a_nm).max()),
        "recovered": recovered,
        "final_altitude_error_m": float(abs(h[-1] - recover_height_m)),
        "final_xy_error_m": float(np.hypot(tr.pos_enu_m[-1, 0], tr.pos_enu_m[-1, 1])),
        "duration_s": float(t[-1]),
    }
