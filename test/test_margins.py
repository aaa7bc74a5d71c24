"""The margin analysis against closed forms and against closed-loop simulation (a second method)."""
import dataclasses
import re

import numpy as np
import pytest

from helpers import CONFIG, ctrl_params, sim_params
from quad_bringup import config
from quad_bringup.margins import LoopSpec, SampledLoop, analyse, delay_margin, margins


@pytest.fixture(scope="module")
def veh():
    return config.load_plant(CONFIG / "paper_vehicle.yaml").vehicle


@pytest.fixture(scope="module")
def paper_gains():
    return config.load_gains(CONFIG / "paper_gains_1khz.yaml")


def spec(veh, rate, latency=0.0, lag=0.0):
    return LoopSpec(rate, latency, veh, dataclasses.replace(sim_params().motors, time_constant_s=lag))


def test_paper_gains_at_75_hz_match_the_sampled_rate_loop_pole(veh, paper_gains):
    """ω_{k+1} = (1 - K_d T/J) ω_k for the fastest axis (smallest principal moment): ρ ≈ |1 - K_d T/J_min|."""
    j_min = np.linalg.eigvalsh(veh.inertia)[0]
    expect = abs(1 - paper_gains.kd_diag[0] / (75.0 * j_min))
    r = analyse(spec(veh, 75.0), paper_gains)
    assert not r["stable"]
    assert r["spectral_radius"] == pytest.approx(expect, rel=0.05)


def test_paper_gains_at_1khz_show_the_lightly_damped_1hz_mode(veh, paper_gains):
    r = analyse(spec(veh, 1000.0), paper_gains)
    assert r["stable"]
    assert r["min_damping_ratio"] < 0.2
    assert r["least_damped_natural_freq_hz"] == pytest.approx(1.0, abs=0.2)


def test_flight_gains_at_75_hz_are_stable_with_margins(veh):
    g = ctrl_params().gains
    m = margins(spec(veh, 75.0, 0.010, 0.030), g)
    assert m["stable"] and m["min_damping_ratio"] > 0.5
    lo, hi = m["kd_factor_range"]
    assert lo < 0.7 and hi > 3.0
    assert m["position_gain_factor_range"][1] > 2.0
    assert m["delay_margin_s"] > 0.03


def test_linear_verdict_agrees_with_simulating_the_same_map(veh):
    """Second method: iterate the nonlinear one-period map from a small perturbation. Just inside the
    K_d margin it decays; just outside it grows."""
    g = ctrl_params().gains
    sp = spec(veh, 75.0, 0.010, 0.030)
    hi = margins(sp, g)["kd_factor_range"][1]

    def grows(factor):
        loop = SampledLoop(sp, dataclasses.replace(g, kd_diag=tuple(factor * k for k in g.kd_diag)))
        x0 = loop.equilibrium()
        x = x0.copy()
        x[10] += 1e-4                        # a small roll rate
        for _ in range(600):
            x = loop.step(x)
        return np.linalg.norm(x[10:13]) > 1e-4
    assert not grows(0.9 * hi)
    assert grows(1.1 * hi)


# Every shipped gain set states the check it passes and what it measured, in its header; the numbers in
# docs/flight-gains.md and docs/tracking-mode.md are these.
CHECK = re.compile(r"quadfly gains check --(gains|controller) config/(\S+) --rate (\S+) --latency (\S+)"
                   r"(?: --link-latency (\S+))? --motor-lag (\S+)\n#\s+measured: spectral radius ([\d.]+), "
                   r"least damping ([\d.]+), delay margin (\d+) ms")
SHIPPED = sorted(p for p in CONFIG.glob("controller_*.yaml") if "gains:" in p.read_text()) + [  # not the overlays
    CONFIG / "paper_gains_1khz.yaml"]
STATED = [(p, m) for p in SHIPPED for m in CHECK.finditer(p.read_text())]


def test_every_shipped_gain_set_states_its_check():
    assert {p for p, _ in STATED} == set(SHIPPED)


@pytest.mark.parametrize("path,m", STATED, ids=[f"{p.name}@{m.group(5) or 0}" for p, m in STATED])
def test_each_shipped_gain_set_has_the_margins_it_states(veh, path, m):
    """At the rate, latencies and motor lag its header names: stable, with the spectral radius and the
    least damping it states, and at least its stated delay margin (to the 1 ms it is rounded down to)."""
    kind, name, rate, lat, link, lag, rho, zeta, dm_ms = m.groups()
    assert name == path.name
    if kind == "controller":
        c = config.load_controller([path])
        gains, tracking = c.gains, (c.tracking if c.mode == "tracking" else None)
    else:
        gains, tracking = config.load_gains(path), None
    sp = dataclasses.replace(spec(veh, float(rate), float(lat), float(lag)), link_latency_s=float(link or 0.0))
    r = analyse(sp, gains, tracking)
    assert r["stable"]
    assert r["spectral_radius"] == pytest.approx(float(rho), abs=0.002)
    assert r["min_damping_ratio"] == pytest.approx(float(zeta), abs=0.01)
    hi = 2e-3 * float(dm_ms) + 0.01
    dm = delay_margin(sp, gains, tracking, hi=hi, iters=int(np.ceil(np.log2(hi / 2e-4))))
    assert float(dm_ms) * 1e-3 <= dm < (float(dm_ms) + 1.5) * 1e-3
