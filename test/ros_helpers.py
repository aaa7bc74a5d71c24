"""Helpers for the multi-process ROS 2 tests: a domain per test, the nodes as real processes, and a
probe node in the test process that watches topics and calls services (after waiting for them)."""
from __future__ import annotations

import math
import os
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from quad_common.domain import lease

# Leases taken during the current test; conftest releases them when the test ends.
LEASES: list = []


def new_domain_id() -> int:
    """A domain id leased for this test alone, host-wide: no other test, in this run or in a parallel
    one, and no ``quadfly fly`` gets it while the test runs (quad_common.domain)."""
    lz = lease("test")
    LEASES.append(lz)
    return lz.domain


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return env


BEST_EFFORT = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1)
LATCHED = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Probe:
    """An rclpy context of its own on ``domain`` with one node."""

    def __init__(self, domain: int, name: str = "test_probe", use_sim_time: bool = False):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        from rclpy.parameter import Parameter
        self.node = Node(name, context=self.ctx,
                         parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.msgs: dict[str, list] = {}

    def sub(self, msg_type, topic: str, qos=10, keep: int = 100000):
        lst = self.msgs.setdefault(topic, [])

        def cb(m):
            lst.append(m)
            if len(lst) > keep:
                del lst[0]
        self.node.create_subscription(msg_type, topic, cb, qos)
        return lst

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, pred, timeout_s: float, what: str = "condition") -> None:
        end = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > end:
                raise TimeoutError(f"{what} not met within {timeout_s} s")
            self.ex.spin_once(timeout_sec=0.05)

    def call(self, srv_type, name: str, request, timeout_s: float = 20.0):
        cli = self.node.create_client(srv_type, name)
        self.spin_until(cli.service_is_ready, timeout_s, f"service {name}")
        fut = cli.call_async(request)
        self.spin_until(fut.done, timeout_s, f"answer of {name}")
        return fut.result()

    def now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def wait_exit(proc, timeout_s: float) -> int:
    end = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < end:
        time.sleep(0.05)
    return proc.poll()


def finite(*v) -> bool:
    return all(math.isfinite(x) for x in v)
