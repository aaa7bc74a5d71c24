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
