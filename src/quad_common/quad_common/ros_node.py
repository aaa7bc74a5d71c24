"""ROS 2 glue the suite's nodes share: the one module of quad_common that imports rclpy.

* ``run_node(factory, name, params_cls=...)``: the Jazzy node skeleton (init, spin, clean shutdown on
  Ctrl-C/SIGTERM, a bad configuration reported as one line with exit code 2, never a traceback); before
  ``rclpy.init`` it reads the ``--params-file`` files and ``-p`` values with the offline tools' reader
  (``check_args``: one path, one verdict), and ``--help``/``-h`` prints the parameters;
* ``diagnostics(...)``: one DiagnosticArray from a dict of values;
* ``NodeParams(node, cls)`` declares one ROS parameter per field of ``cls`` (nested sets as dotted
names), each with a descriptor (type, description with unit, range, read-only where asked), reads
the values given by ``--params-file``/``-p``, refuses unknown keys, builds the frozen dataclass
(which validates), and from then on refuses any ``set_parameters`` that would make it invalid;
accepted changes are handed over as one new, complete parameter set.
"""
from __future__ import annotations

import faulthandler
import os
import sys
import threading
import time
import typing
from collections.abc import Callable, Iterable
from typing import Any, Generic, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy_impl
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .config import ConfigError, from_params, param_specs
from .executor_node import make_executor, take_queued  # noqa: F401  (take_queued re-exported)
from .params_file import node_params, parse_value
from .stamps import set_stamp, stamp_to_s  # noqa: F401  (re-exported for the nodes)



class NeverExecuted(CallbackGroup):
    """A callback group no executor runs: its subscriptions stay out of every executor's wait set, and
    their owner takes their messages itself (``sub.handle.take_message``, as rclpy's executor does):
    the controller's mocap hot path (hot_path.py), the recorder's and the mission client's one pass per
    wake-up. rclpy's ``Executor.can_execute`` asks the group (executors.py)."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass

RCLError = _rclpy_impl.RCLError     # what rcl's failures raise (rclpy has no public name for it)

T = TypeVar("T")

# QoS of the suite's interfaces, in one place so that publishers and subscribers agree.
# vrpn_mocap publishes with rclcpp::SensorDataQoS (BEST_EFFORT, VOLATILE, KEEP_LAST 5); depth 5 on our side
# too, so that a burst of poses from its 100 Hz poll (a 120-360 Hz server) is not overwritten in the queue.
MOCAP_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=5,
                       durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1)
# The controller's publisher keeps the last 10 for a reader that falls behind (the recorder, on a busy host,
# lost commands with depth 1: the next one replaced them before it took them); a reader of depth 1 (the
# bridge) still takes only the newest.
COMMAND_PUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)


def latched_qos(depth: int = 1) -> QoSProfile:
    """RELIABLE + TRANSIENT_LOCAL: a late joiner gets the last ``depth`` messages (flight state)."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


LATCHED_QOS = latched_qos(1)


def quiet_publisher() -> PublisherEventCallbacks:
    """``event_callbacks`` for a publisher off the control loop's path (logs, internal signals, diagnostics):
    no QoS-event handlers. rclpy gives every publisher and subscription two by default (incompatible QoS,
    incompatible type, each a warning), and the default executor rebuilds its wait set with every one of them
    at each wake-up: ~7 us of Python each (docs/benchmarks.md, "Where the node path's time goes"). The
    loop's inputs and its command keep theirs; the subscriber's side still warns."""
    return PublisherEventCallbacks(use_default_callbacks=False)


def quiet_subscription() -> SubscriptionEventCallbacks:
    """``event_callbacks`` for a subscription off the loop's path (quiet_publisher): the publisher's side warns."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)


# Parameters rclpy declares on every node by itself.
ROS_OWN = frozenset({"use_sim_time", "start_type_description_service", "qos_overrides"})


def _ptype(hint: Any) -> Parameter.Type:
    if hint is bool:
        return Parameter.Type.BOOL
    if hint is int:
        return Parameter.Type.INTEGER
    if hint is float:
        return Parameter.Type.DOUBLE
    if hint is str:
        return Parameter.Type.STRING
    if typing.get_origin(hint) is tuple:
        return Parameter.Type.DOUBLE_ARRAY
    raise TypeError(f"no ROS parameter type for {hint!r}")


def descriptor(name: str, hint: Any, meta: dict, read_only: bool) -> ParameterDescriptor:
    unit = f" [{meta['unit']}]" if meta.get("unit") else ""
    d = ParameterDescriptor(name=name, description=f"{meta.get('doc', '')}{unit}", read_only=read_only)
    choices = meta.get("choices")
    if choices:
        d.additional_constraints = "one of: " + ", ".join(choices)
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None or hi is not None) and hint in (float, int):
        if hint is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(lo) if lo is not None else -sys.float_info.max,
                to_value=float(hi) if hi is not None else sys.float_info.max, step=0.0)]
        else:
            d.integer_range = [IntegerRange(from_value=int(lo) if lo is not None else -(2 ** 63),
                                            to_value=int(hi) if hi is not None else 2 ** 63 - 1, step=0)]
        if meta.get("lo_open") or meta.get("hi_open"):
            d.additional_constraints = (d.additional_constraints + "; " if d.additional_constraints else "") + \
                ("exclusive bounds" if meta.get("lo_open") and meta.get("hi_open") else
                 "lower bound exclusive" if meta.get("lo_open") else "upper bound exclusive")
    return d


class NodeParams(Generic[T]):
    """The parameter set ``cls`` of ``node``, declared, validated and kept valid."""

    def __init__(self, node: Node, cls: type[T], read_only: Iterable[str] = (),
                 on_change: Callable[[T], None] | None = None):
        self.node = node
        self.cls = cls
        self.specs = param_specs(cls)
        self.names = [n for n, _, _ in self.specs]
        ro = set(read_only)
        overrides = node._parameter_overrides   # what --params-file and -p gave this node
        _ints_as_floats(overrides, self.specs)
        unknown = sorted(set(overrides) - set(self.names) - ROS_OWN)
        if unknown:
            raise ConfigError(f"{node.get_name()}: unknown parameter(s) in the params file or -p: "
                              f"{', '.join(unknown)}")
        missing = []
        for name, hint, meta in self.specs:
            if name not in overrides:
                missing.append(name)
                continue
            try:
                node.declare_parameter(name, _ptype(hint), descriptor(name, hint, meta, name in ro))
            except Exception as e:  # rclpy raises its own types for a wrong type or a value out of range
                raise ConfigError(f"{node.get_name()}: parameter {name} = {overrides[name].value!r}: "
                                  f"{type(e).__name__}: {e}") from None
        if missing:
            raise ConfigError(f"{node.get_name()}: missing parameter(s): {', '.join(missing)} "
                              "(every number lives in a params file; see config/)")
        self.value: T = self._build({n: node.get_parameter(n).value for n in self.names})
        self._on_change = on_change
        self._pending: T | None = None
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def _build(self, flat: dict[str, Any]) -> T:
        flat = {k: (list(v) if not isinstance(v, (str, bool, int, float)) else v) for k, v in flat.items()}
        return from_params(self.cls, flat, source=self.node.get_name())

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        flat = {n: self.node.get_parameter(n).value for n in self.names}
        for p in params:
            if p.name in ROS_OWN:
                continue
            if p.name not in flat:
                return SetParametersResult(successful=False, reason=f"unknown parameter {p.name}")
            flat[p.name] = p.value
        try:
            self._pending = self._build(flat)
        except (ConfigError, TypeError, ValueError) as e:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Parameter]) -> None:
        if self._pending is not None and any(p.name in self.names for p in params):
            self.value, self._pending = self._pending, None
            if self._on_change is not None:
                self._on_change(self.value)


def _ints_as_floats(overrides: dict, specs) -> None:
    """``1`` for a float parameter, as the offline reader takes it (rclpy would refuse the INTEGER)."""
    for name, hint, _ in specs:
        o = overrides.get(name)
        if o is None:
            continue
        if hint is float and o.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(o.value))
        elif typing.get_origin(hint) is tuple and o.type_ == Parameter.Type.INTEGER_ARRAY:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in o.value])


def ros_args(argv: list[str]) -> tuple[list[str], dict[str, Any]]:
    """The ``--params-file`` files and ``-p name:=value`` overrides among the ``--ros-args`` of argv."""
    files: list[str] = []
    over: dict[str, Any] = {}
    in_ros, i = False, 0
    while i < len(argv):
        a = argv[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in ("--params-file", "-p", "--param"):
            if i + 1 >= len(argv):
                raise ConfigError(f"{a} needs a value")
            v = argv[i + 1]
            if a == "--params-file":
                files.append(v)
            else:
                name, sep, text = v.partition(":=")
                if not sep or not name:
                    raise ConfigError(f"-p {v}: expected name:=value")
                over[name] = parse_value(f"-p {name}", text)
            i += 1
        i += 1
    return files, over


def check_args(cls: type[T], name: str, argv: list[str]) -> T:
    """The parameter set ``argv`` gives node ``name``, by the reader the offline tools use; ConfigError
    (one line, naming the file) when ROS would refuse it or when it is not a valid ``cls``."""
    files, over = ros_args(argv)
    flat = node_params(files, name) if files else {}
    flat.update(over)
    flat = {k: v for k, v in flat.items() if k not in ROS_OWN}
    return from_params(cls, flat, source=f"{name} [{', '.join(files) or 'no params file'}]")


def help_text(cls: type, name: str) -> str:
    """Every parameter of ``cls``: name, type, unit, range, description."""
    lines = [f"usage: {name} --ros-args --params-file FILE [--params-file FILE ...] [-p name:=value ...]",
             "", f"parameters of {name} (all required; every number lives in a params file, see config/):", ""]
    for pname, hint, meta in param_specs(cls):
        t = {bool: "bool", int: "int", float: "float", str: "string"}.get(hint) or \
            f"float[{len(typing.get_args(hint))}]"
        lo, hi = meta.get("lo"), meta.get("hi")
        rng = ""
        if lo is not None or hi is not None:
            rng = f"{'(' if meta.get('lo_open') else '['}{lo}, {hi}{')' if meta.get('hi_open') else ']'}"
        if meta.get("choices"):
            rng = "one of " + ", ".join(meta["choices"])
        unit = f" [{meta['unit']}]" if meta.get("unit") else ""
        lines.append(f"  {pname}  ({t}{unit}{', ' + rng if rng else ''})")
        lines.append(f"      {meta.get('doc', '')}")
    return "\n".join(lines) + "\n"


def diagnostics(name: str, hardware_id: str, level: int, message: str, values: dict[str, str], stamp) -> DiagnosticArray:
    st = DiagnosticStatus(name=name, hardware_id=hardware_id, level=level, message=message,
                          values=[KeyValue(key=k, value=v) for k, v in values.items()])
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = stamp
    return arr


def run_node(factory, name: str, args=None, spin=None, on_exit=None,
             config_errors: tuple[type[BaseException], ...] = (ConfigError,), params_cls: type | None = None) -> int:
    """``factory()`` builds the node; ``spin(node)`` runs it (default ``rclpy.spin``); ``on_exit(node)``
    runs before it is destroyed. ``params_cls``: the node's parameter set, checked from the command line
    before anything starts, and printed by ``--help``. Returns the process exit code."""
    argv = list(sys.argv if args is None else args)
    if params_cls is not None:
        ros_part = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
        if any(a in ("-h", "--help") for a in argv if a not in ros_part):
            sys.stdout.write(help_text(params_cls, name))
            return 0
        try:
            check_args(params_cls, name, argv)
        except ConfigError as e:
            print(f"{name}: {e}", file=sys.stderr)
            return 2
    try:
        rclpy.init(args=args)
    except Exception as e:          # rcl's own argument/params parser: one line, not a traceback
        print(f"{name}: {' '.join(str(e).split())[:500]}", file=sys.stderr)
        return 2
    node = None
    # The clock starts when the stop does: at Ctrl-C/SIGTERM (rclpy's C signal handler shuts the
    # context down, without Python's on_shutdown callbacks: a watcher thread sees it) or when the
    # spin returns, whichever comes first; a stall anywhere after that ends the process.
    stall = _StallGuard(name, rclpy.get_default_context())
    # The default executor exists before the node does: a node announces itself in its constructor (the
    # controller's latched flight state), so a Ctrl-C can come right after it, and one landing inside an
    # executor's constructor leaves a half-built executor whose __del__ prints a traceback (colcon test).
    executor = None if spin is not None else make_executor()
    try:
        node = factory()
        if spin is not None:
            spin(node)
        else:
            executor.add_node(node)
            executor.spin()
    except config_errors as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C shut the context down under a spinning executor: rclpy then raises RCLError
        # ("context is not valid") from the wait set instead of ExternalShutdownException. A clean stop.
    finally:
        stall.arm()
        if executor is not None and node is not None:
            executor.remove_node(node)      # as rclpy.spin does: a node held by a wait set cannot be destroyed
        if node is not None:
            if on_exit is not None:
                try:
                    on_exit(node)
                except Exception as e:  # the node is going away: say it, do not mask the exit
                    print(f"{name}: on exit: {e}", file=sys.stderr)
            node.destroy_node()
        try:
            rclpy.try_shutdown()
        except RCLError:
            # rclpy's SIGINT handler shut the context down between try_shutdown's ok() and its shutdown()
            # ("rcl_shutdown already called"): the end state asked for. Seen in the colcon test.
            if rclpy.ok():
                raise
        stall.cancel()
    return 0


TEARDOWN_GRACE_S = 10.0


class _StallGuard:
    """A stop that stalls must not keep the process alive: TEARDOWN_GRACE_S after the stop began, the
    stacks of every thread go to stderr (for whoever finds it) and the process exits with code 1.

    Seen once in the colcon test: a realtime sim still up 20 s after SIGINT. A guard made of Python
    threads cannot end a process whose main thread is blocked in C with the GIL held (rclpy's teardown
    calls into rcl/rmw/DDS without releasing it): no Python thread runs again, so it never fires
    (test_ros_params: a node holding the GIL in libc sleep() outlived a Python timer by 20 s). So the
    exit comes from faulthandler's watchdog, a C thread that needs no GIL; a Python timer 1 s earlier
    only adds a line naming the node when Python can still run."""

    def __init__(self, name: str, context):
        self.name = name
        self._timer = None
        self._lock = threading.Lock()
        self._context = context
        threading.Thread(target=self._watch, daemon=True, name="stop-watch").start()

    def _watch(self) -> None:
        while self._context.ok():
            time.sleep(0.1)
        self.arm()

    def arm(self) -> None:
        with self._lock:
            if self._timer is None:
                faulthandler.dump_traceback_later(TEARDOWN_GRACE_S + 1.0, exit=True, file=sys.stderr)
                self._timer = threading.Timer(TEARDOWN_GRACE_S, self._fire)
                self._timer.daemon = True
                self._timer.start()

    def cancel(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
                faulthandler.cancel_dump_traceback_later()

    def _fire(self) -> None:
        print(f"{self.name}: the stop stalled for {TEARDOWN_GRACE_S:g} s; stacks follow, then exit",
              file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(1)
