"""quadfly gains certify end to end on a small N (the command line, its files and plots), the replay
of a failing seed reproducing its entry, the inputs against their distributions, and the replayed
flight's params files flown through quadfly fly over DDS."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from helpers import CONFIG, ROOT
from quad_batch.engine import pack
from quad_bringup import certify as C
from quad_bringup import config
from quad_bringup.cli import main
from quad_common.config import ConfigError
from ros_helpers import new_domain_id, ros_env

TRACKING = CONFIG / "controller_tracking_75hz.yaml"


def certify_file(tmp_path, **values) -> str:
    """config/certify.yaml with some values replaced (``key: "old" -> "new"`` by the line's key)."""
    text = (CONFIG / "certify.yaml").read_text()
    lines = []
    for line in text.splitlines():
        key = line.strip().split(":")[0]
        if key in values and ":" in line:
            indent = line[:len(line) - len(line.lstrip())]
            line = f"{indent}{key}: {values[key]}"
        lines.append(line)
    f = tmp_path / "certify.yaml"
    f.write_text("\n".join(lines) + "\n")
    return str(f)


# wide enough that some flights fail and some crash: latency up to 90 ms, CoM offsets up to 2 cm
HARSH = {"flight_s": "4.0", "settle_s": "1.0", "chunk_flights": "7", "worst_plotted": "3",
         "latency_s": "[0.005, 0.09]", "com_offset_m": "[0.0, 0.02]", "score_from_s": "0.5"}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("certify")
    cf = certify_file(d, **HARSH)
    out = d / "out"
    assert main(["gains", "certify", "--controller", str(TRACKING), "--samples", "40", "--out", str(out),
                 "--certify", cf, "--workers", "1", "--quiet"]) == 0
    return cf, out, json.loads((out / "results.json").read_text())


def test_certify_writes_every_flight_with_its_seed_inputs_and_figures(campaign):
    cf, out, res = campaign
    cp = C.load_certify(cf)
    fl = res["flights"]
    assert [f["seed"] for f in fl] == list(range(cp.first_seed, cp.first_seed + 40))
    for f in fl:
        assert f["scenario"] == cp.enabled[f["seed"] % len(cp.enabled)]
        assert set(f["inputs"]) == set(C.INPUTS) and len(f["inputs"]["thrust_map_error"]) == 4
        sc = getattr(cp.scenarios, f["scenario"])
        ok = not f["crashed"] and f["rms_m"] <= sc.pass_rms_m and f["max_m"] <= sc.pass_max_m
        assert f["passed"] == ok
        assert (f["crash_time_s"] is not None) == f["crashed"]
    s = res["summary"]
    assert s["all"]["flights"] == 40 and s["all"]["passed"] == sum(f["passed"] for f in fl)
    assert sum(s[n]["flights"] for n in cp.enabled) == 40
    assert 0 < s["all"]["passed"] < 40 and s["all"]["crashed"] > 0         # the harsh file fails some
    md = (out / "results.md").read_text()
    assert f"Pass rate {100 * s['all']['pass_rate']:.1f} %" in md and "--replay SEED" in md
    for png in ("pass_rate.png", "failure_map.png", "worst.png"):
        assert (out / png).stat().st_size > 10_000, png


def test_replay_of_a_failing_seed_reproduces_its_entry_and_writes_flyable_files(campaign, tmp_path, capsys):
    cf, _, res = campaign
    failed = next(f for f in res["flights"] if f["crashed"])
    assert main(["gains", "certify", "--controller", str(TRACKING), "--certify", cf, "--replay", str(failed["seed"]),
                 "--out", str(tmp_path)]) == 1                 # it fails again
    d = tmp_path / f"replay-{failed['seed']}"
    assert json.loads((d / "flight.json").read_text()) == failed
    assert json.loads(capsys.readouterr().out)["crash_time_s"] == failed["crash_time_s"]
    assert (d / "controller.yaml").read_bytes() == TRACKING.read_bytes()
    sim = config.load_sim_node([d / "sim.yaml"])          # what quadfly fly validates before it starts
    base = config.load_sim_node([CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml"])
    i = failed["inputs"]
    assert sim.vehicle.mass_kg == base.vehicle.mass_kg * i["mass_factor"]
    assert sim.mocap.seed == failed["seed"] and sim.mocap.latency_s == i["latency_s"]
    assert sim.mocap.rate_hz == i["rate_hz"] and sim.motors.time_constant_s == i["motor_time_constant_s"]
    assert (d / "trajectory.png").stat().st_size > 10_000


def test_the_fast_rows_of_a_campaign_are_the_packed_flight_specs(campaign):
    """certify.flight_batch patches the packed row of the scenario; pack(flight_spec) builds and
    validates each flight's SimParams: the two give the kernel the same numbers, bit for bit."""
    cf, _, _ = campaign
    setup = C.Setup.load(TRACKING, certify_file=cf)
    seeds = list(range(1, 30))
    fast, inputs = C.flight_batch(setup, seeds)
    specs = [C.flight_spec(setup.ctrl, setup.world, setup.cp, s) for s in seeds]
    slow = pack([s for s, _ in specs])
    for f in ("law", "W", "C", "R", "x0", "seed"):
        assert np.array_equal(getattr(fast, f), getattr(slow, f)), f
    assert inputs == [i for _, i in specs]


def test_inputs_follow_their_distributions():
    setup = C.Setup.load(TRACKING)
    d = setup.cp.distributions
    draws = [C.draw_inputs(d, s) for s in range(2000)]
    for name in ("mass_factor", "latency_s", "rate_hz", "noise_factor", "com_offset_m"):
        lo, hi = getattr(d, name)
        x = np.array([v[name] for v in draws])
        assert x.min() >= lo and x.max() <= hi
        # uniform: mean (lo + hi)/2 with standard error (hi - lo)/sqrt(12 n); 5 standard errors
        assert abs(x.mean() - (lo + hi) / 2) < 5 * (hi - lo) / math.sqrt(12 * len(x))
    e = np.array([v["thrust_map_error"] for v in draws])
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 0.1          # per motor, independent
    assert C.draw_inputs(d, 77) == C.draw_inputs(d, 77)


def test_hover_equivalent_of_the_offset_and_the_thrust_error_by_hand():
    """Offset c: the motors sit at p - c, so τ = (-c_y T, c_x T, 0). Thrust error e on motor 1 alone
    at T/4: ΔT = e T/4, Δτ = (y_1, -x_1, s_1 k_m) e T/4 (docs of quad_sim_node.motors)."""
    setup = C.Setup.load(TRACKING)
    inputs = C.draw_inputs(setup.cp.distributions, 5)
    inputs.update(com_offset_m=0.004, com_direction_rad=math.pi / 2, thrust_map_error=[0.0, 0.0, 0.0, 0.0])
    spec, _ = C.flight_spec(setup.ctrl, setup.world, setup.cp, 5)
    spec = C.FlightSpec(spec.controller, C.true_world(setup.world, setup.cp, inputs, 5), spec.scenario, spec.mixer)
    t = spec.world.vehicle.mass_kg * spec.world.vehicle.gravity_mps2
    f, tq = C.hover_equivalent(spec, inputs)
    assert f == (0.0, 0.0, 0.0) and tq == pytest.approx((-0.004 * t, 0.0, 0.0), abs=1e-15)
    inputs.update(com_offset_m=0.0, thrust_map_error=[0.02, 0.0, 0.0, 0.0])
    spec = C.FlightSpec(spec.controller, C.true_world(setup.world, setup.cp, inputs, 5), spec.scenario, spec.mixer)
    m = spec.world.motors
    x1, y1 = m.positions_flu_m[0], m.positions_flu_m[1]
    f, tq = C.hover_equivalent(spec, inputs)
    q = 0.02 * t / 4
    assert f[2] == pytest.approx(q) and tq == pytest.approx((y1 * q, -x1 * q, m.yaw_signs[0] * m.yaw_moment_coeff_m * q))


def test_bad_certify_files_are_refused_with_the_field(tmp_path):
    with pytest.raises(ConfigError, match="mass_factor"):
        C.load_certify(certify_file(tmp_path, mass_factor="[1.2, 0.9]"))
    with pytest.raises(ConfigError, match="latency_s"):
        C.load_certify(certify_file(tmp_path, latency_s="[0.0, 2.0]"))        # beyond the physical bound
    f = tmp_path / "typo.yaml"
    f.write_text((CONFIG / "certify.yaml").read_text().replace("rate_hz:", "rate_hertz:"))
    with pytest.raises(ConfigError, match="rate_hertz"):
        C.load_certify(f)


def test_progress_shows_rate_and_eta(capsys):
    from quad_batch.campaign import Progress
    p = Progress(10, "gains certify")
    p.update(10)
    err = capsys.readouterr().err
    assert "10/10 flights" in err and "flights/s" in err and "ETA" in err


@pytest.mark.timeout(300)
def test_a_replayed_flight_flies_through_quadfly_fly(tmp_path):
    """The replay's sim.yaml and controller.yaml start the nodes (quadfly fly, lockstep over DDS) and the
    short mission succeeds with that sample's vehicle and motion capture."""
    cf = certify_file(tmp_path, latency_s="[0.01, 0.015]", com_offset_m="[0.0, 0.001]", mass_factor="[1.05, 1.1]")
    assert main(["gains", "certify", "--controller", str(TRACKING), "--certify", cf, "--replay", "3",
                 "--out", str(tmp_path)]) == 0
    d = tmp_path / "replay-3"
    out = tmp_path / "fly"
    p = subprocess.run([sys.executable, "-m", "quad_bringup.cli", "fly", "--out", str(out), "--quiet", "--no-record",
                        "--sim", str(d / "sim.yaml"), "--controller", str(d / "controller.yaml"),
                        "--mission", str(ROOT / "test" / "missions" / "hil_short.yaml")],
                       env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=280)
    assert p.returncode == 0, p.stdout + p.stderr
    assert json.loads((out / "summary.json").read_text())["result"] == "success"
