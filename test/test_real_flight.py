"""The real-flight bringup's cores: the controller's preflight gate (safety.require_preflight), the
preflight report, and the operator console's screen and keys (no ROS; test_teleop_ros flies them)."""
import dataclasses as dc

from test_safety import DT, Synth, params, vstate


def on_ground_with_link(s: Synth) -> None:
    for _ in range(3):
        s.sample((0.0, 0.0, 0.0))
    s.core.on_vehicle_state(vstate(s.t, stage_armed=False), s.t)


def test_arming_waits_for_the_preflight_acknowledgement():
    s = Synth(params(require_vehicle_link=True, require_preflight=True))
    on_ground_with_link(s)
    ok, why = s.core.arm(s.t)
    assert not ok and why.startswith("preflight: the preflight report has not passed")
    assert ";" not in why                                         # the only failing row
    ok, why = s.core.acknowledge_preflight(s.t)
    assert ok, why
    ok, why = s.core.arm(s.t)
    assert ok, why


def test_the_acknowledgement_is_refused_while_an_interlock_fails():
    s = Synth(params(require_vehicle_link=True, require_preflight=True))
    for _ in range(3):
        s.sample((0.0, 0.0, 0.0))
    ok, why = s.core.acknowledge_preflight(s.t)                   # no vehicle_state from the bridge
    assert not ok and "vehicle_state: no vehicle_state" in why and s.core.preflight_passed_s is None
    s.core.on_vehicle_state(vstate(s.t, battery_v=9.0), s.t)
    ok, why = s.core.acknowledge_preflight(s.t)
    assert not ok and why == "preflight not acknowledged: battery: 9.00 V (minimum 10.5 V)"
    assert not s.core.arm(s.t)[0]


def test_not_required_is_a_passing_row():
    s = Synth(params(require_vehicle_link=False, require_preflight=False))
    on_ground_with_link(s)
    row = s.core.preflight(s.t)[-1]
    assert (row.name, row.ok) == ("preflight", True) and "not required" in row.detail
    assert s.core.arm(s.t)[0]


def test_the_report_passes_on_the_arming_rows_and_the_link_limits_only():
    from quad_bringup.real_flight import FlightParams, evaluate, passed
    from quad_sosm_control.safety import ARM_CHECKS
    p = FlightParams(settle_s=1.0, timeout_s=10.0, mocap_rate_min_hz=60.0, link_rtt_p95_max_s=0.2,
                     link_loss_max=0.05, link_answers_min=2)
    link = {"rtt_median_s": "0.0600", "rtt_p95_s": "0.0700", "timesync_loss": "0.000", "timesync_answered": "5"}
    ctrl = [{"name": n, "ok": True, "detail": ""} for n in ARM_CHECKS] + [
        {"name": "stage_armed", "ok": False, "detail": "not armed yet"},
        {"name": "preflight", "ok": False, "detail": "not yet"}]
    assert passed(evaluate({"link": link}, 75.0, ctrl, p, ARM_CHECKS))       # take-off rows and the ack: informational
    assert not passed(evaluate({"link": link}, 50.0, ctrl, p, ARM_CHECKS))   # mocap too slow
    assert not passed(evaluate({"link": dict(link, rtt_p95_s="0.3")}, 75.0, ctrl, p, ARM_CHECKS))
    assert not passed(evaluate({"link": dict(link, timesync_loss="0.1")}, 75.0, ctrl, p, ARM_CHECKS))
    assert not passed(evaluate({"link": {}}, 75.0, ctrl, p, ARM_CHECKS))     # no RTT measured: not passed
    bad = [dict(r, ok=r["name"] != "battery") for r in ctrl]
    assert not passed(evaluate({"link": link}, 75.0, bad, p, ARM_CHECKS))
    assert not passed(evaluate({"link": link}, 75.0, None, p, ARM_CHECKS))   # the controller did not answer


class FakeOperator:
    """The calls the console makes, in order (the DDS test flies the real OperatorNode)."""

    def __init__(self, controller_up: bool):
        self.calls, self.view = [], {}
        self.clients_ = {n: type("C", (), {"service_is_ready": lambda self, up=controller_up or n == "kill": up})()
                         for n in ("arm", "takeoff", "land", "disarm", "emergency_stop", "kill")}

    def call(self, name, done=None):
        self.calls.append(name)


def test_the_kill_key_calls_the_bridge_first_and_does_not_need_the_controller():
    from quad_bringup.teleop import Console, TeleopParams
    tp = TeleopParams(refresh_hz=10.0, service_timeout_s=0.5, controller_silent_s=2.5, mocap_stale_s=0.1)
    up = FakeOperator(True)
    Console(up, tp, fd_in=0).key("k")
    assert up.calls == ["kill", "emergency_stop"]
    down = FakeOperator(False)
    c = Console(down, tp, fd_in=0)
    c.key(" ")
    assert down.calls == ["kill"] and any("controller dead?" in m for m in c.messages)
    assert not c.controller_alive()
