"""quad_common.executor_node.LeanExecutor against rclpy's SingleThreadedExecutor (the oracle): the same
callbacks run for the same traffic, for every kind of entity rclpy's executor serves (subscriptions with and
without MessageInfo, timers, guard conditions, services and clients, coroutine callbacks and tasks, QoS-event
waitables), entities added and destroyed while it runs, callback groups that refuse execution, and shutdown.

Each case has an rclpy context and a DDS domain of its own. No timing assertion: every wait is a generous
bound for a loaded host (the condition, not the time, is what is checked)."""
from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32, String
from std_srvs.srv import Trigger

from quad_common.executor_node import EXECUTOR_ENV, LeanExecutor, make_executor
from quad_common.ros_node import NeverExecuted
from ros_helpers import new_domain_id

pytestmark = pytest.mark.timeout(180)
BOUND_S = 30.0      # a wait's bound: far beyond what any case needs on a quiet host
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(params=[LeanExecutor, SingleThreadedExecutor], ids=["lean", "rclpy"])
def ros(request):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id())
    ex = request.param(context=ctx)
    nodes = []

    def node(name: str) -> Node:
        n = Node(name, context=ctx)
        ex.add_node(n)
        nodes.append(n)
        return n
    yield ctx, ex, node
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown()
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, pred, what: str) -> None:
    end = time.monotonic() + BOUND_S
    while not pred():
        assert time.monotonic() < end, f"{what}: not within {BOUND_S} s"
        ex.spin_once(timeout_sec=0.05)


def matched(ex, pub, sub_count=1):
    spin_until(ex, lambda: pub.get_subscription_count() >= sub_count, "publisher matched")


def test_subscriptions_get_every_message_in_order_with_and_without_info(ros):
    ctx, ex, node = ros
    a, b = node("a"), node("b")
    got, infos = [], []
    b.create_subscription(Int32, "n", lambda m: got.append(m.data), RELIABLE)
    b.create_subscription(Int32, "n", lambda m, info: infos.append((m.data, info["source_timestamp"])), RELIABLE)
    pub = a.create_publisher(Int32, "n", RELIABLE)
    matched(ex, pub, 2)
    for k in range(50):
        pub.publish(Int32(data=k))
    spin_until(ex, lambda: len(got) == 50 and len(infos) == 50, "50 messages on both subscriptions")
    assert got == list(range(50))
    assert [d for d, _ in infos] == list(range(50))
    assert all(t > 0 for _, t in infos)       # a real MessageInfo from the rmw, not a stand-in


def test_timers_fire_and_a_cancelled_timer_does_not(ros):
    ctx, ex, node = ros
    n = node("t")
    ticks, cancelled = [], []
    n.create_timer(0.01, lambda: ticks.append(1))
    c = n.create_timer(0.01, lambda: cancelled.append(1))
    c.cancel()
    spin_until(ex, lambda: len(ticks) >= 5, "five ticks of a 10 ms timer")
    assert cancelled == []


def test_guard_condition_callback_once_per_trigger(ros):
    ctx, ex, node = ros
    n = node("g")
    calls = []
    gc = n.create_guard_condition(lambda: calls.append(1))
    for k in range(1, 4):
        gc.trigger()
        spin_until(ex, lambda k=k: len(calls) == k, f"guard callback {k}")
    ex.spin_once(timeout_sec=0.1)       # nothing triggered: no further call
    assert len(calls) == 3


def test_service_and_client_through_spin_until_future_complete(ros):
    ctx, ex, node = ros
    srv_node, cli_node = node("srv"), node("cli")

    def answer(req, resp):
        resp.success, resp.message = True, "plain"
        return resp

    async def answer_async(req, resp):
        resp.success, resp.message = True, "coroutine"
        return resp
    srv_node.create_service(Trigger, "plain", answer)
    srv_node.create_service(Trigger, "coro", answer_async)
    for name in ("plain", "coro"):
        cli = cli_node.create_client(Trigger, name)
        spin_until(ex, cli.service_is_ready, f"service {name}")
        fut = cli.call_async(Trigger.Request())
        ex.spin_until_future_complete(fut, timeout_sec=BOUND_S)
        assert fut.done(), name
        assert fut.result().message == ("plain" if name == "plain" else "coroutine")


def test_task_awaiting_a_call_and_a_coroutine_subscription(ros):
    ctx, ex, node = ros
    n = node("task")
    n.create_service(Trigger, "s", lambda req, resp: setattr(resp, "message", "ok") or resp)
    cli = n.create_client(Trigger, "s")
    spin_until(ex, cli.service_is_ready, "service s")

    async def call():
        r = await cli.call_async(Trigger.Request())
        return r.message
    task = ex.create_task(call)
    spin_until(ex, task.done, "the task")
    assert task.result() == "ok"

    got = []

    async def on_msg(m):
        got.append(m.data)
    n.create_subscription(Int32, "c", on_msg, RELIABLE)
    pub = n.create_publisher(Int32, "c", RELIABLE)
    matched(ex, pub)
    pub.publish(Int32(data=7))
    spin_until(ex, lambda: got == [7], "the coroutine subscription")


def test_entities_created_and_destroyed_while_spinning(ros):
    ctx, ex, node = ros
    n = node("dyn")
    pub = n.create_publisher(Int32, "d", RELIABLE)
    late, gone = [], []
    made = []

    def make():       # a subscription created from inside a callback, while the executor runs
        if not made:
            made.append(n.create_subscription(Int32, "d", lambda m: late.append(m.data), RELIABLE))
    n.create_timer(0.01, make)
    spin_until(ex, lambda: made, "the timer made its subscription")
    matched(ex, pub)
    pub.publish(Int32(data=1))
    spin_until(ex, lambda: late == [1], "the new subscription's message")

    doomed = n.create_subscription(Int32, "d", lambda m: gone.append(m.data), RELIABLE)
    spin_until(ex, lambda: pub.get_subscription_count() == 2, "the second subscription matched")
    pub.publish(Int32(data=2))
    spin_until(ex, lambda: gone == [2] and late == [1, 2], "both subscriptions")
    assert n.destroy_subscription(doomed)
    spin_until(ex, lambda: pub.get_subscription_count() == 1, "the destroyed subscription unmatched")
    pub.publish(Int32(data=3))
    spin_until(ex, lambda: late == [1, 2, 3], "the survivor")
    assert gone == [2]


def test_a_group_that_refuses_execution_is_never_served(ros):
    ctx, ex, node = ros
    n = node("never")
    hidden, shown = [], []
    sub = n.create_subscription(Int32, "h", lambda m: hidden.append(m), RELIABLE, callback_group=NeverExecuted())
    n.create_subscription(Int32, "h", lambda m: shown.append(m.data), RELIABLE)
    pub = n.create_publisher(Int32, "h", RELIABLE)
    matched(ex, pub, 2)
    pub.publish(Int32(data=5))
    spin_until(ex, lambda: shown == [5], "the served subscription")
    assert hidden == []
    with sub.handle:        # still queued for its owner, who takes it (ros_node.take_queued)
        assert sub.handle.take_message(sub.msg_type, False)[0].data == 5


def test_qos_event_waitable_calls_back(ros):
    """An incompatible QoS (a BEST_EFFORT writer, a RELIABLE reader) reaches the reader's event handler: the
    waitable path (add_to_wait_set, is_ready, take_data, execute)."""
    ctx, ex, node = ros
    n = node("qos")
    from rclpy.event_handler import SubscriptionEventCallbacks
    seen = []
    n.create_subscription(String, "q", lambda m: None, QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
                          event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda e: seen.append(e)))
    n.create_publisher(String, "q", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                                               durability=DurabilityPolicy.VOLATILE))
    spin_until(ex, lambda: seen, "the incompatible-QoS event")
    assert seen[0].total_count >= 1


def test_shutdown_from_another_thread_ends_spin(ros):
    ctx, ex, node = ros
    n = node("stop")
    spinning = threading.Event()
    n.create_timer(0.05, spinning.set)        # the shutdown lands inside spin(), not before it
    ended = []

    def run():
        try:
            ex.spin()
        except ExternalShutdownException:
            pass
        ended.append(True)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    assert spinning.wait(60)
    rclpy.shutdown(context=ctx)
    t.join(BOUND_S)
    assert ended == [True], "spin() did not return after rclpy.shutdown"


def test_destroy_node_after_remove_node_frees_the_node():
    """The executor holds its entities' handles between wake-ups; remove_node gives them back, so that
    destroy_node() frees them at once (rclpy defers a destroy while a handle is held): the subscription's
    DDS reader is gone, as a publisher elsewhere sees."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id())
    try:
        ex = LeanExecutor(context=ctx)
        other = Node("other", context=ctx)
        pub = other.create_publisher(Int32, "x", 10)
        n = Node("held", context=ctx)
        n.create_subscription(Int32, "x", lambda m: None, 10)
        n.create_timer(0.01, lambda: None)
        ex.add_node(n)
        spin_until(ex, lambda: pub.get_subscription_count() == 1, "matched")
        ex.spin_once(timeout_sec=0.05)
        assert ex.rebuilds == 1
        ex.remove_node(n)
        n.destroy_node()
        end = time.monotonic() + BOUND_S
        while pub.get_subscription_count() != 0:
            assert time.monotonic() < end, "the destroyed node's reader is still matched"
            time.sleep(0.05)
        other.destroy_node()
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_the_wait_set_is_built_once_for_a_steady_node():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id())
    try:
        ex = LeanExecutor(context=ctx)
        n = Node("steady", context=ctx)
        ticks = []
        n.create_timer(0.005, lambda: ticks.append(1))
        ex.add_node(n)
        spin_until(ex, lambda: len(ticks) >= 20, "twenty ticks")
        assert ex.rebuilds == 1 and ex.wakes >= 20
        n.create_subscription(Int32, "y", lambda m: None, 10)        # a change: one more build
        spin_until(ex, lambda: len(ticks) >= 25, "five more ticks")
        assert ex.rebuilds == 2
        ex.remove_node(n)
        n.destroy_node()
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_make_executor_choice(monkeypatch):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=new_domain_id())
    try:
        monkeypatch.delenv(EXECUTOR_ENV, raising=False)
        assert type(make_executor(ctx)) is LeanExecutor
        monkeypatch.setenv(EXECUTOR_ENV, "rclpy")
        assert type(make_executor(ctx)) is SingleThreadedExecutor
        monkeypatch.setenv(EXECUTOR_ENV, "events")
        with pytest.raises(ValueError, match="QUAD_ROS_EXECUTOR = 'events'"):
            make_executor(ctx)
    finally:
        rclpy.try_shutdown(context=ctx)
