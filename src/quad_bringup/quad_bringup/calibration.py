"""`quadfly calibrate thrust STAND.csv`: the bridge's thrust map from thrust-stand data. No ROS.

Stand file (CSV, a header line, ``#`` comments): one row per reading, columns

    motor      1-4, in the bridge's order (PX4 quad-x: front-right, back-left, front-left, back-right)
    pulse_us   ESC pulse width [µs]
    thrust_n   measured thrust [N] (a scale reads grams: x 9.80665e-3)
    torque_nm  optional: reaction torque about the rotor axis [N·m] (its magnitude is used)
    voltage_v  optional: battery voltage at the reading [V]

Model (quad_bridge/thrust_map.py): f(u, V) = (c + b x + a x²)(V/V_ref)^k, x = (u − u_db)/(u_max − u_db),
f = 0 for u ≤ u_db. The dead band end u_db of a motor is its highest pulse with no thrust (≤
``zero_thrust_n``) below its first reading with thrust, so the sweep must start below the dead band.
a, b, c are a linear least-squares fit of the readings with thrust; with voltages that span at least
``min_voltage_span_v`` and do not simply follow the sweep (|corr(V, u)| ≤
``max_voltage_pulse_correlation``: sweep at several battery levels), k is fitted too (the 1-D minimum of the summed squared residuals over k, each
k with its own linear fit), with V_ref the median voltage; without, V_ref and k stay those of the base
bridge file. k_m (mixer.yaw_moment_coeff_m) = Σ|τ|f / Σf² over the readings with thrust.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from quad_common.config import ConfigError, Validated, param

REQUIRED = ("motor", "pulse_us", "thrust_n")
OPTIONAL = ("torque_nm", "voltage_v")


class CalibrationError(ConfigError):
    """Stand data that cannot give a thrust map: said with the file, the line and the value."""


@dataclass(frozen=True)
class CalibrationParams(Validated):
    zero_thrust_n: float = param("readings at or below this are 'no thrust' (the stand's noise floor)", "N",
                                 lo=0.0, hi=1.0)
    min_points_per_motor: int = param("readings with thrust a motor needs at least", "", lo=4, hi=100000)
    max_rms_residual_n: float = param("a fit whose RMS residual is larger is refused", "N", lo=0.0, lo_open=True,
                                      hi=5.0)
    min_voltage_span_v: float = param("the voltage exponent is fitted only if the readings' voltages span this",
                                      "V", lo=0.01, hi=20.0)
    voltage_exponent_max: float = param("k is searched in [0, this]", "", lo=0.5, hi=4.0)
    max_voltage_pulse_correlation: float = param(
        "k is not fitted when |corr(voltage, pulse)| of the readings exceeds this: a single sweep whose battery "
        "sags along it cannot tell k from the curve's shape (sweep at several battery levels)", "", lo=0.1, hi=1.0)


@dataclass
class Readings:
    motor: np.ndarray
    pulse_us: np.ndarray
    thrust_n: np.ndarray
    torque_nm: np.ndarray | None
    voltage_v: np.ndarray | None


def read_stand_csv(path: str | Path) -> Readings:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read: {e.strerror}") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise CalibrationError(f"{path}: no data (expected a header line {','.join(REQUIRED)}[,torque_nm][,voltage_v])")
    header = [h.strip() for h in next(csv.reader([lines[0][1]]))]
    missing = [c for c in REQUIRED if c not in header]
    unknown = [c for c in header if c not in REQUIRED + OPTIONAL]
    if missing or unknown:
        raise CalibrationError(f"{path}: line {lines[0][0]}: header {header}: "
                               + "; ".join(([f"missing column(s) {missing}"] if missing else []) +
                                           ([f"unknown column(s) {unknown}"] if unknown else [])))
    cols: dict[str, list[float]] = {c: [] for c in header}
    for n, line in lines[1:]:
        row = [v.strip() for v in next(csv.reader([line]))]
        if len(row) != len(header):
            raise CalibrationError(f"{path}: line {n}: {len(row)} values, the header has {len(header)}")
        for c, v in zip(header, row):
            try:
                x = float(v)
            except ValueError:
                raise CalibrationError(f"{path}: line {n}: {c} = {v!r} is not a number") from None
            if not math.isfinite(x):
                raise CalibrationError(f"{path}: line {n}: {c} = {v!r} is not finite")
            cols[c].append(x)
    if not cols["motor"]:
        raise CalibrationError(f"{path}: a header but no readings")
    motor = np.array(cols["motor"])
    bad = [m for m in motor if m not in (1.0, 2.0, 3.0, 4.0)]
    if bad:
        raise CalibrationError(f"{path}: motor = {bad[0]:g}: motors are numbered 1-4")
    return Readings(motor.astype(int), np.array(cols["pulse_us"]), np.array(cols["thrust_n"]),
                    np.array(cols["torque_nm"]) if "torque_nm" in cols else None,
                    np.array(cols["voltage_v"]) if "voltage_v" in cols else None)


@dataclass
class MotorFit:
    deadband_us: float
    a: float
    b: float
    c: float
    residuals_n: np.ndarray
    pulse_us: np.ndarray
    thrust_n: np.ndarray
    scale: np.ndarray          # (V/V_ref)^k of each reading with thrust
    yaw_moment_coeff_m: float | None

    def curve(self, pulse_us, pwm_max_us: float):
        u = np.asarray(pulse_us, dtype=float)
        x = (np.minimum(u, pwm_max_us) - self.deadband_us) / (pwm_max_us - self.deadband_us)
        return np.where(u > self.deadband_us, self.c + self.b * x + self.a * x * x, 0.0)


def _linear_fit(x, y):
    """(a, b, c) of c + b x + a x² by least squares."""
    m = np.column_stack([x * x, x, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(m, y, rcond=None)
    return sol


def fit_thrust(r: Readings, p: CalibrationParams, base, source: str = "stand data"):
    """Per-motor fits and the voltage model. ``base``: the bridge's ThrustMapParams (endpoints, and V_ref,
    k when the data cannot give them). Returns (motor fits, v_ref, k, k_fitted)."""
    pwm_min, pwm_max = base.pwm_min_us, base.pwm_max_us
    out_of_range = (r.pulse_us < pwm_min) | (r.pulse_us > pwm_max)
    if out_of_range.any():
        i = int(np.argmax(out_of_range))
        raise CalibrationError(f"{source}: motor {r.motor[i]}: pulse_us = {r.pulse_us[i]:g} outside the ESC endpoints "
                               f"[{pwm_min:g}, {pwm_max:g}] of the bridge file")
    neg = r.thrust_n < -p.zero_thrust_n
    if neg.any():
        i = int(np.argmax(neg))
        raise CalibrationError(f"{source}: motor {r.motor[i]}: thrust_n = {r.thrust_n[i]:g} at {r.pulse_us[i]:g} µs is "
                               f"below -zero_thrust_n: tare the stand (or the sign of the load cell is reversed)")
    sel = {}
    for m in (1, 2, 3, 4):
        idx = np.flatnonzero(r.motor == m)
        if len(idx) == 0:
            raise CalibrationError(f"{source}: no readings of motor {m}: the map needs all four")
        idx = idx[np.argsort(r.pulse_us[idx])]
        on = r.thrust_n[idx] > p.zero_thrust_n
        if not on.any():
            raise CalibrationError(f"{source}: motor {m}: no reading above zero_thrust_n = {p.zero_thrust_n} N")
        first = int(np.argmax(on))
        if first == 0:
            raise CalibrationError(f"{source}: motor {m}: thrust already at its lowest pulse {r.pulse_us[idx[0]]:g} µs: "
                                   f"start the sweep below the dead band (a reading with no thrust)")
        u_db = float(r.pulse_us[idx[first - 1]])
        fit_idx = idx[first:]
        stalled = fit_idx[r.thrust_n[fit_idx] <= p.zero_thrust_n]
        if len(stalled):
            raise CalibrationError(f"{source}: motor {m}: no thrust at {r.pulse_us[stalled[0]]:g} µs above the dead band "
                                   f"end {u_db:g} µs: a motor that stopped during the sweep?")
        if len(fit_idx) < p.min_points_per_motor:
            raise CalibrationError(f"{source}: motor {m}: {len(fit_idx)} readings with thrust, at least "
                                   f"{p.min_points_per_motor} needed")
        sel[m] = (u_db, fit_idx)

    def fits_at(k: float, v_ref: float):
        fits, sse = {}, 0.0
        for m, (u_db, idx) in sel.items():
            x = (r.pulse_us[idx] - u_db) / (pwm_max - u_db)
            scale = (r.voltage_v[idx] / v_ref) ** k if r.voltage_v is not None else np.ones(len(idx))
            a, b, c = _linear_fit(x, r.thrust_n[idx] / scale)
            res = (c + b * x + a * x * x) * scale - r.thrust_n[idx]
            sse += float(res @ res)
            fits[m] = (a, b, c, res, scale)
        return fits, sse

    v_ref, k, k_fitted = base.voltage_ref_v, base.voltage_exponent, False
    if r.voltage_v is not None:
        v_ref = float(np.median(r.voltage_v))
        on = np.concatenate([idx for _, idx in sel.values()])
        spread = float(np.ptp(r.voltage_v[on])) >= p.min_voltage_span_v
        corr = abs(float(np.corrcoef(r.voltage_v[on], r.pulse_us[on])[0, 1])) if spread else 1.0
        if spread and corr <= p.max_voltage_pulse_correlation:
            from scipy.optimize import minimize_scalar
            best = minimize_scalar(lambda kk: fits_at(kk, v_ref)[1], bounds=(0.0, p.voltage_exponent_max),
                                   method="bounded", options={"xatol": 1e-4})
            k, k_fitted = float(best.x), True
    fits, _ = fits_at(k, v_ref)
    out = {}
    for m, (u_db, idx) in sel.items():
        a, b, c, res, scale = fits[m]
        rms = float(np.sqrt(np.mean(res ** 2)))
        if rms > p.max_rms_residual_n:
            raise CalibrationError(f"{source}: motor {m}: RMS residual {rms:.4f} N > max_rms_residual_n = "
                                   f"{p.max_rms_residual_n} N: the readings do not follow one curve")
        km = None
        if r.torque_nm is not None:
            f = r.thrust_n[idx]
            km = float(np.abs(r.torque_nm[idx]) @ f / (f @ f))
        out[m] = MotorFit(u_db, float(a), float(b), float(c), res, r.pulse_us[idx], r.thrust_n[idx], scale, km)
    return out, v_ref, k, k_fitted


def thrust_map_params(fits, v_ref: float, k: float, base):
    """The fitted ThrustMapParams (validated: a curve that does not increase is refused here)."""
    try:
        return replace(base, deadband_us=tuple(fits[m].deadband_us for m in (1, 2, 3, 4)),
                       coeff_a_n=tuple(fits[m].a for m in (1, 2, 3, 4)),
                       coeff_b_n=tuple(fits[m].b for m in (1, 2, 3, 4)),
                       coeff_c_n=tuple(max(0.0, fits[m].c) for m in (1, 2, 3, 4)),
                       voltage_ref_v=v_ref, voltage_exponent=k)
    except ConfigError as e:
        raise CalibrationError(f"the fitted curve is not a thrust map: {e}") from None


def write_results(out: Path, csv_path: Path, fits, tm, k_fitted: bool, bridge_file: Path) -> dict:
    """thrust_map.yaml (the bridge's params section), fit.json, residuals.csv, thrust_fit.png."""
    import yaml
    out.mkdir(parents=True, exist_ok=True)
    section = {"thrust_map": {"deadband_us": list(tm.deadband_us), "coeff_a_n": [round(v, 5) for v in tm.coeff_a_n],
                              "coeff_b_n": [round(v, 5) for v in tm.coeff_b_n],
                              "coeff_c_n": [round(v, 5) for v in tm.coeff_c_n],
                              "voltage_ref_v": round(tm.voltage_ref_v, 3),
                              "voltage_exponent": round(tm.voltage_exponent, 4)}}
    kms = [f.yaw_moment_coeff_m for f in fits.values() if f.yaw_moment_coeff_m is not None]
    if kms:
        section["mixer"] = {"yaw_moment_coeff_m": round(float(np.mean(kms)), 6)}
    head = (f"# quadfly calibrate thrust {csv_path}: the bridge's thrust map. Use after {bridge_file.name}\n"
            f"# (later params files win): --params-file {bridge_file} --params-file {out / 'thrust_map.yaml'}\n")
    (out / "thrust_map.yaml").write_text(head + yaml.safe_dump({"quad_bridge": {"ros__parameters": section}},
                                                               sort_keys=False))
    summary = {"source": str(csv_path), "voltage_ref_v": tm.voltage_ref_v, "voltage_exponent": tm.voltage_exponent,
               "voltage_exponent_fitted": k_fitted, "motors": {}}
    with open(out / "residuals.csv", "w") as f:
        f.write("motor,pulse_us,thrust_n,fit_n,residual_n\n")
        for m, ft in fits.items():
            for u, y, e in zip(ft.pulse_us, ft.thrust_n, ft.residuals_n):
                f.write(f"{m},{u:g},{y:.6g},{y + e:.6g},{e:.6g}\n")
            summary["motors"][str(m)] = {
                "deadband_us": ft.deadband_us, "a_n": ft.a, "b_n": ft.b, "c_n": ft.c, "points": int(len(ft.pulse_us)),
                "rms_residual_n": float(np.sqrt(np.mean(ft.residuals_n ** 2))),
                "max_abs_residual_n": float(np.max(np.abs(ft.residuals_n))), "yaw_moment_coeff_m": ft.yaw_moment_coeff_m}
    (out / "fit.json").write_text(json.dumps(summary, indent=2) + "\n")
    _plot(out / "thrust_fit.png", fits, tm)
    return summary


def _plot(path: Path, fits, tm) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    u = np.linspace(tm.pwm_min_us, tm.pwm_max_us, 400)
    names = ("1 front-right", "2 back-left", "3 front-left", "4 back-right")
    for m, ft in fits.items():
        line, = ax.plot(u, ft.curve(u, tm.pwm_max_us), label=f"motor {names[m - 1]}")
        ax.plot(ft.pulse_us, ft.thrust_n / ft.scale, ".", color=line.get_color(), ms=4)
        axr.plot(ft.pulse_us, ft.residuals_n * 1e3, ".-", color=line.get_color(), ms=3, lw=0.5)
    ax.set_ylabel(f"thrust at {tm.voltage_ref_v:.2f} V [N]")
    ax.set_title(f"thrust map fit (k = {tm.voltage_exponent:.2f}); dots: readings scaled to V_ref")
    ax.legend()
    ax.grid(alpha=0.3)
    axr.set_xlabel("pulse [µs]")
    axr.set_ylabel("residual [mN]")
    axr.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def calibrate(csv_path: Path, out: Path, params: CalibrationParams, bridge_files) -> dict:
    from . import config
    base = config.load_bridge(bridge_files)
    r = read_stand_csv(csv_path)
    fits, v_ref, k, k_fitted = fit_thrust(r, params, base.thrust_map, str(csv_path))
    tm = thrust_map_params(fits, v_ref, k, base.thrust_map)
    return write_results(Path(out), Path(csv_path), fits, tm, k_fitted, Path(bridge_files[-1]))
