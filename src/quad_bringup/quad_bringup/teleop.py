"""``quadfly teleop``: the operator console, a plain-ANSI terminal screen. No ROS here: the screen is
drawn from ``OperatorNode.view`` (bringup_node.py) and the keys map to actions.

Keys: a arm, t take-off, l land, h hold (command_pose where the vehicle is), d disarm, e emergency_stop,
k or SPACE kill, q quit. The kill calls the bridge's ``~/kill`` first (minimum pulses and DISARM,
latched, independent of the controller), then the controller's ``emergency_stop``; a controller that
does not answer within ``service_timeout_s``, or whose diagnostics have stopped, is shown as NOT
RESPONDING: the bridge's kill is then what stopped the motors.
"""
from __future__ import annotations

import math
import os
import select
import sys
import termios
import time
import tty
from dataclasses import dataclass

from quad_common.config import Validated, param

KEYS = {"a": "arm", "t": "takeoff", "l": "land", "h": "hold", "d": "disarm", "e": "emergency_stop", "k": "kill",
        " ": "kill", "q": "quit"}


@dataclass(frozen=True)
class TeleopParams(Validated):
    refresh_hz: float = param("screen refresh rate", "Hz", lo=1.0, hi=60.0)
    service_timeout_s: float = param("a service not answered within this is NOT RESPONDING", "s", lo=0.05, hi=10.0)
    controller_silent_s: float = param("the controller's /diagnostics (1 Hz) older than this: NOT RESPONDING", "s",
                                       lo=1.0, hi=60.0)
    mocap_stale_s: float = param("motion capture older than this is shown STALE", "s", lo=0.01, hi=10.0)


def _f(v, fmt: str = "{:.3f}") -> str:
    """A number (or the text of one, as diagnostics carry it) formatted; '-' when unknown."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return "-"
    return fmt.format(x) if math.isfinite(x) else "-"


def ms(v) -> str:
    """Seconds (a number or its text) as milliseconds."""
    try:
        return _f(float(v) * 1e3, "{:.1f}")
    except (TypeError, ValueError):
        return "-"


def render(view: dict, now_s: float, mocap_rate_hz: float, controller_alive: bool, messages: list[str],
           p: TeleopParams) -> str:
    """The whole screen as text (lines), from the operator node's ``view``."""
    v = view.get("vehicle") or {}
    link = view.get("link") or {}
    age = None if view.get("mocap_stamp_s") is None else now_s - view["mocap_stamp_s"]
    pos, ref = view.get("pos_enu"), view.get("ref_enu")
    vec = lambda x: "-" if x is None else "({:+.3f}, {:+.3f}, {:+.3f})".format(*x)   # noqa: E731
    lines = [
        "quadfly teleop    a arm  t take-off  l land  h hold  d disarm  e e-stop  k/SPACE KILL  q quit",
        "",
        f"state     {view.get('state') or '?':<12} failsafe {view.get('failsafe') or '?':<10} "
        f"controller {'alive' if controller_alive else 'NOT RESPONDING'}",
        f"mocap     age {_f(age)} s {'STALE' if age is None or age > p.mocap_stale_s else 'ok   '}  "
        f"rate {mocap_rate_hz:.1f} Hz",
        f"position  {vec(pos)} m ENU   reference {vec(ref)} m",
        f"vehicle   heartbeat {_f(v.get('heartbeat_age_s'), '{:.2f}')} s  stage {v.get('stage_state') or '-'} "
        f"armed {v.get('stage_armed')}  battery {_f(v.get('battery_v'), '{:.2f}')} V  "
        f"killed {'YES' if v.get('killed') else 'no'}",
        f"link      RTT median {ms(link.get('rtt_median_s'))} ms  p95 {ms(link.get('rtt_p95_s'))} ms  "
        f"loss {link.get('timesync_loss') or '-'}  one way {ms(link.get('link_latency_s'))} ms",
        f"last      {view.get('last_transition') or '-'}",
        "",
    ]
    return "\n".join(lines + messages[-8:])


class Console:
    """Runs the screen and the keys on a terminal (cbreak, no echo) around an ``OperatorNode``."""

    def __init__(self, node, p: TeleopParams, fd_in: int | None = None, out=None):
        self.node, self.p = node, p
        self.fd_in = sys.stdin.fileno() if fd_in is None else fd_in
        self.out = out or sys.stdout
        self.messages: list[str] = []
        self._estop_sent: float | None = None
        self._estop_answered = True

    def say(self, text: str) -> None:
        self.messages.append(time.strftime("%H:%M:%S ") + text)

    def controller_alive(self) -> bool:
        d = self.node.view.get("controller_diag_s")
        silent = d is None or time.monotonic() - d > self.p.controller_silent_s
        late = (not self._estop_answered and self._estop_sent is not None
                and time.monotonic() - self._estop_sent > self.p.service_timeout_s)
        return not silent and not late

    def key(self, ch: str) -> bool:
        """Act on one key; False to quit."""
        action = KEYS.get(ch.lower() if ch != " " else ch)
        n = self.node
        if action is None:
            return True
        if action == "quit":
            return False
        if action == "kill":
            # The bridge first: it needs no controller; then the controller, whose answer may never come.
            t0 = time.monotonic()
            n.call("kill", lambda ok, msg: self.say(f"KILL bridge: {'done' if ok else 'FAILED'} "
                                                   f"({(time.monotonic() - t0) * 1e3:.0f} ms): {msg}"))
            self._estop_sent, self._estop_answered = time.monotonic(), False

            def estop(ok, msg):
                self._estop_answered = True
                self.say(f"KILL emergency_stop: {'done' if ok else 'refused'}: {msg}")
            if n.clients_["emergency_stop"].service_is_ready():
                n.call("emergency_stop", estop)
            else:
                self.say("KILL emergency_stop: the controller's service is gone (controller dead?): the bridge's "
                         "kill stopped the motors")
            self.say("KILL sent: bridge ~/kill, then emergency_stop")
            return True
        if action == "hold":
            self.say("hold: command_pose where the vehicle is" if n.hold_here() else "hold: no motion capture")
            return True
        if not n.clients_[action].service_is_ready():
            self.say(f"{action}: the controller does not offer it (not running?)")
            return True
        n.call(action, lambda ok, msg, a=action: self.say(f"{a}: {'accepted' if ok else 'REFUSED'}: {msg}"))
        return True

    def draw(self) -> None:
        n = self.node
        alive = self.controller_alive()
        extra = [] if alive or self._estop_sent is None else [
            "CONTROLLER NOT RESPONDING: the bridge's kill holds the motors at minimum (latched)"]
        text = render(n.view, n.now_s(), n.mocap_rate_hz(), alive, self.messages + extra, self.p)
        self.out.write("\x1b[H\x1b[2J" + text.replace("\n", "\r\n") + "\r\n")
        self.out.flush()

    def run(self) -> None:
        tty_mode = os.isatty(self.fd_in)
        old = termios.tcgetattr(self.fd_in) if tty_mode else None
        if tty_mode:
            tty.setcbreak(self.fd_in)
        period = 1.0 / self.p.refresh_hz
        try:
            next_draw = 0.0
            while True:
                self.node.spin_for(0.0)
                r, _, _ = select.select([self.fd_in], [], [], 0.01)
                if r:
                    data = os.read(self.fd_in, 16).decode(errors="replace")
                    if not data:
                        return
                    if not all(self.key(c) for c in data):
                        return
                    next_draw = 0.0
                if time.monotonic() >= next_draw:
                    self.draw()
                    next_draw = time.monotonic() + period
        finally:
            if old is not None:
                termios.tcsetattr(self.fd_in, termios.TCSADRAIN, old)
