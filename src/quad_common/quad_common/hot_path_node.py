"""A hot path for a few subscriptions: a thread of their own, waiting on its own rclpy wait set.

Why: rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python from every entity of the node at
each wake-up (~130 us in the controller, docs/benchmarks.md "Where the node path's time goes"), and a
message on the control loop's path pays that before its callback runs. ``HotPath`` serves the
subscriptions given to it (the mocap pose and twist in the controller, the command in the latency probe)
from one thread that builds its wait set once (those subscriptions, a stop guard condition and rclpy's
SIGINT guard condition), and at each wake-up takes every queued message (``take_message``, what the
executor itself calls) and hands each subscription's batch to its handler, in the order the subscriptions
were added, under the lock the caller gives (the lock its main-thread callbacks take too: the node's
state is touched by one thread at a time).

The main executor never sees these subscriptions: they belong to a callback group whose ``can_execute``
is False (rclpy's ``Executor.can_execute``, executors.py), so it neither waits on them nor takes from
them. Their QoS-event handlers (incompatible QoS/type warnings) move to the node's default group: the
main executor still serves those.

ROS glue like ros_node.py (this module imports rclpy); nothing here knows about a controller.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from contextlib import ExitStack

from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition

from .ros_node import NeverExecuted, take_queued

# Bound of one wait [ns] while nothing arrives: the loop rechecks the context (a shutdown by a signal
# handler that did not trigger the SIGINT guard, e.g. rclpy.shutdown from another thread) at this period.
IDLE_WAIT_NS = 200_000_000



Batch = list    # [(msg, MessageInfo dict), ...], oldest first


class HotPath:
    """Subscriptions of ``node`` served by a thread (``start``/``stop``), each batch under ``lock``.

    ``subscribe(msg_type, topic, qos, handler)`` before ``start``; ``handler(batch)`` gets every message the
    subscription's queue held at that wake-up, oldest first, as (msg, info). A handler that raises stops
    the thread and the exception is kept (``error``) and re-raised by ``stop``: a failure is not silent.
    """

    def __init__(self, node: Node, lock, name: str = "hot_path", threaded: bool = True):
        """``threaded=False``: no thread; the subscriptions are the main executor's, and a message on any
        of them runs the same pass (every subscription's queue, in order) in its callback. For lockstep
        flights (use_sim_time): each sample wakes the node twice there (its /clock on the main executor,
        the pose), and two threads trading the GIL cost the lockstep ~6 ms a pose (measured: a recorded
        mission at 1.0 simulated s per wall s threaded, 2.3 with the executor; 2026-12-22, load 2-3)."""
        self.node = node
        self.lock = lock
        self.name = name
        self.threaded = threaded
        self.group = NeverExecuted() if threaded else None
        self._entries: list[tuple[object, Callable[[Batch], None]]] = []
        self._stop_gc: GuardCondition | None = None
        self._sigint_gc: SignalHandlerGuardCondition | None = None
        self._thread: threading.Thread | None = None
        self._stopping = False
        self.error: BaseException | None = None
        self.wakes = 0               # wake-ups of the wait set (for tests and diagnostics)
        self.thread_id: int | None = None

    def subscribe(self, msg_type, topic: str, qos, handler: Callable[[Batch], None], **kw):
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: subscribe({topic}) after start")
        if not self.threaded:
            k = len(self._entries)
            sub = self.node.create_subscription(msg_type, topic, lambda msg, info: self._pass((k, (msg, info))),
                                                qos, **kw)
            self._entries.append((sub, handler))
            return sub
        sub = self.node.create_subscription(msg_type, topic, _never_called, qos, callback_group=self.group, **kw)
        # The QoS-event handlers (a waitable each) would share the hidden group: the main executor serves them.
        default = self.node.default_callback_group
        for eh in sub.event_handlers:
            eh.callback_group = default
            default.add_entity(eh)
        self._entries.append((sub, handler))
        return sub

    @property
    def subscriptions(self) -> list:
        return [s for s, _ in self._entries]

    def _pass(self, first=None) -> None:
        """One wake-up, threaded or not: every subscription's queue in the order they were added, each batch
        to its handler under the lock; unthreaded, ``first`` is the executor's message in hand, (index of its
        subscription, (msg, info)), first in that subscription's batch."""
        self.wakes += 1
        for k, (sub, handler) in enumerate(self._entries):
            batch = [first[1]] if first is not None and k == first[0] else []
            batch.extend(take_queued(sub, sub.raw))
            if batch:
                with self.lock:
                    handler(batch)

    def start(self) -> None:
        if not self.threaded:
            self.thread_id = threading.get_ident()      # the executor's thread
            return
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: started twice")
        context = self.node.context
        self._stop_gc = GuardCondition(None, None, context=context)
        self._sigint_gc = SignalHandlerGuardCondition(context)
        context.on_shutdown(self._wake)      # rclpy.shutdown() from any thread wakes the wait (held weakly)
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()

    def _wake(self) -> None:
        self._stopping = True
        try:
            self._stop_gc.trigger()
        except Exception:       # already destroyed: the thread has ended
            pass

    def stop(self, timeout_s: float = 5.0) -> None:
        """Wake the thread and wait for it to end; re-raises a handler's exception."""
        t = self._thread
        if t is None:
            return
        self._wake()            # a dead context: the thread sees it within IDLE_WAIT_NS anyway
        t.join(timeout_s)
        if t.is_alive():
            raise RuntimeError(f"{self.name}: the hot-path thread did not stop within {timeout_s} s")
        self._thread = None
        for gc in (self._stop_gc, self._sigint_gc):
            try:
                gc.destroy()
            except Exception:   # destroyed with the context already
                pass
        if self.error is not None:
            e, self.error = self.error, None
            raise RuntimeError(f"{self.name}: a handler failed: {e!r}") from e

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def serving(self) -> bool:
        """The mocap inputs are being served: by the thread, or (unthreaded) by the executor."""
        return self.running or (not self.threaded and self.error is None)

    def _run(self) -> None:
        self.thread_id = threading.get_ident()
        context = self.node.context
        try:
            with ExitStack() as stack:
                # Held for the thread's life: a handle in use cannot be destroyed under the wait (rclpy's
                # Destroyable defers destroy_node's free to the exit of the last `with`).
                for s, _ in self._entries:
                    stack.enter_context(s.handle)
                stack.enter_context(self._stop_gc.handle)
                stack.enter_context(self._sigint_gc.handle)
                stack.enter_context(context.handle)
                ws = _rclpy.WaitSet(len(self._entries), 2, 0, 0, 0, 0, context.handle)
                subs = [s.handle for s, _ in self._entries]
                guards = (self._stop_gc.handle, self._sigint_gc.handle)
                while not self._stopping and context.ok():
                    ws.clear_entities()
                    for h in subs:
                        ws.add_subscription(h)
                    for g in guards:
                        ws.add_guard_condition(g)
                    ws.wait(IDLE_WAIT_NS)        # releases the GIL while it waits
                    if self._stopping or not context.ok():
                        break
                    self._pass()
        except BaseException as e:       # noqa: BLE001 -- kept and re-raised by stop(); a dead context ends quietly
            if context.ok() and not self._stopping:
                self.error = e
                import sys
                import traceback
                print(f"{self.name}: hot-path thread failed:", file=sys.stderr)
                traceback.print_exc()


def _never_called(*_):
    raise AssertionError("a HotPath subscription's callback ran: an executor took its message")
