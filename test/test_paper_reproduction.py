"""The paper's Sec. III claims as numbers, on the cores wired together (plant at 1 ms, controller
at 1 kHz), loaded from the same params files the tools use."""
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from quad_bringup import metrics, paper
from quad_bringup.offline import run_closed_loop
from quad_sim_node.rigid_body import PlantState
from quad_sosm_control import frames
from quad_sosm_control.references import HoldReference


@pytest.fixture(scope="module")
def setup(config_dir):
    return paper.PaperSetup.load(config_dir / "paper_vehicle.yaml", config_dir / "paper_gains_1khz.yaml",
                                 config_dir / "paper_scenarios.yaml")


@pytest.fixture(scope="module")
def regulation(setup):
    return paper.run_regulation(setup)


@pytest.fixture(scope="module")
def loop(setup):
    return paper.run_loop(setup)


def test_regulation_is_fast_smooth_and_without_overshoot(regulation):
    """'Fast yet smooth regulation in position coordinates, without overshoot' (Sec. III-B)."""
    tr, m = regulation
    for a in ("x", "y", "z"):
        # At 20 s every axis is within 1 mm of (0.1, 0.1, 0.5) m.
        assert m[a]["final_error_m"] < 1e-3, (a, m[a])
        # "Without overshoot": below 0.5 % of the step (x, y creep ~0.3 % from σ, see paper-notes).
        assert m[a]["overshoot_pct"] < 0.5, (a, m[a])
        # "Fast": inside the 2 % band within 7 s (the slow pole of the x-y loop is ~0.8 1/s).
        assert m[a]["settling_time_2pct_s"] < 7.0, (a, m[a])
    assert m["z"]["overshoot_pct"] < 0.01      # critically damped altitude loop (l1 = 2, l2 = 1)
    # "Smooth": small attitude excursions and torques, thrust near the weight.
    assert m["max_tilt_deg"] < 5.0
    assert m["max_abs_torque_Nm"] <= 0.6 + 1e-9   # τ_p at t0 = k2 * 0.1 m; τ_a never exceeds it
    assert 0.9 * 0.422 * 9.81 < m["thrust_min_N"] and m["thrust_max_N"] < 1.1 * 0.422 * 9.81
    # The quaternion "remains around zero" (Fig. 3): vector part below 0.03 (3.4° of tilt).
    assert np.abs(tr.q_ia[:, 1:]).max() < 0.03


def test_regulation_x_and_y_mirror_each_other(regulation):
    """Eq. 38 treats x and y alike (k1 = k̄1, k2 = k̄2) and J11 ≈ J22: the two responses agree to
    within 1 % of the step, a check that no sign is flipped between the roll and pitch channels."""
    tr, _ = regulation
    assert np.max(np.abs(tr.pos_enu_m[:, 0] - tr.pos_enu_m[:, 1])) < 1e-3


def test_loop_flips_four_times_and_recovers_level_at_6_m(loop, setup):
    """Sec. III-C: 4 loops at 5 Hz (q0 goes +1 -> -1 -> +1 ...), then level and regulated at 6 m."""
    tr, m, ref = loop
    assert m["loops_completed"] == 4
    assert m["min_q0"] < -0.999
    assert m["recovered"]
    assert m["final_altitude_error_m"] < 0.01
    assert m["final_xy_error_m"] < 0.05
    # Attitude tracks q_d through the loops within 15° (measured ~10°).
    assert m["max_attitude_error_deg"] < 15.0
    # It falls while looping (position control off) but never reaches the ground.
    assert 2.0 < m["altitude_lost_m"] < 9.0
    # The loops end when q_d returns to level: four full turns of the body in 0.8 s.
    during = (tr.t_s >= 14.0) & (tr.t_s < ref.loop_end_s)
    turned = np.sum(tr.omega_flu_rps[during, 0]) * (tr.t_s[1] - tr.t_s[0])
    assert turned == pytest.approx(4 * 2 * np.pi, rel=0.05)


def test_paper_gains_diverge_at_the_75_hz_motion_capture_rate(setup):
    """The paper's gains are continuous-time (K_d/J ≈ 1000 1/s): sampled at 75 Hz the attitude
    loop is unstable (a discrete pole at 1 - K_d T/J ≈ -12). Known and documented, kept as a test
    so that nobody flies them at 75 Hz by mistake."""
    ref = HoldReference(frames.vec_i_from_enu((0.1, 0.1, 0.5)))
    start = PlantState((0.0, 0.0, 1.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0))
    tr = run_closed_loop(setup.sim.vehicle, setup.gains, ref.at, 2.0, 1.0 / (75 * 14), 75.0, start)
    assert tr.tilt_deg.max() > 90.0


def test_the_j33_erratum_matters(setup):
    """With J33 = 4.068e-9 as printed the vehicle is no rigid body; the validation says so."""
    from quad_common.config import ConfigError
    j = list(setup.sim.vehicle.inertia_flu_kgm2)
    j[8] = 4.068e-9
    with pytest.raises(ConfigError, match="triangle inequality"):
        dataclasses.replace(setup.sim.vehicle, inertia_flu_kgm2=tuple(j))


def test_step_metrics_against_a_hand_made_response():
    t = np.linspace(0.0, 10.0, 1001)
    y = 1.0 - np.exp(-t) + 0.1 * np.exp(-((t - 3.0) ** 2) * 4)     # passes 1.0 near t = 3
    m = metrics.step_metrics(t, y, 0.0, 1.0)
    over = float(np.max(y - 1.0)) * 100
    assert m["overshoot_pct"] == pytest.approx(over)
    last_out = t[np.nonzero(np.abs(y - 1.0) > 0.02)[0][-1] + 1]
    assert m["settling_time_2pct_s"] == pytest.approx(last_out)
    assert metrics.count_flips(np.array([1, 0.5, -0.95, -1, 0, 0.95, 1, -0.2, -0.91])) == 3


def test_quadfly_paper_regulation_writes_figures_and_metrics(tmp_path):
    out = tmp_path / "reg"
    r = subprocess.run([sys.executable, "-m", "quad_bringup.cli", "paper", "regulation", "--out", str(out),
                        "--quiet"], capture_output=True, text=True, env={**os.environ}, timeout=300)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) >= {"x", "y", "z", "max_tilt_deg", "max_abs_torque_Nm", "thrust_min_N", "thrust_max_N"}
    assert set(m["x"]) == {"final_error_m", "overshoot_pct", "settling_time_2pct_s"}
    for f in ("fig2_position.png", "fig3_quaternion.png", "fig4_torque_thrust.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_quadfly_reports_a_bad_params_file_without_traceback(tmp_path, config_dir):
    bad = tmp_path / "gains.yaml"
    bad.write_text((config_dir / "paper_gains_1khz.yaml").read_text().replace("alpha: 4.0", "alpha: -4.0"))
    r = subprocess.run([sys.executable, "-m", "quad_bringup.cli", "paper", "regulation", "--out",
                        str(tmp_path / "o"), "--gains", str(bad)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "SosmGains.alpha = -4.0: must be > 0" in r.stderr and "Traceback" not in r.stderr
