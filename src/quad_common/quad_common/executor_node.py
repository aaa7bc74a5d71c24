"""A single-threaded executor that keeps its wait set between wake-ups: ``LeanExecutor``.

Why: rclpy's ``SingleThreadedExecutor`` (rclpy 7.1, executors.py ``_wait_for_ready_callbacks``) rebuilds
its wait set in Python from every entity of every node at each wake-up, wraps each ready callback in a
``Task`` around a coroutine, runs one callback per ``spin_once``, and triggers its own guard condition
twice per callback, so every callback is followed by a second wake-up that finds nothing to do. In the
controller that was ~130 us of Python per wake-up, twice per message (docs/benchmarks.md, "Where the node
path's time goes"), on every hop of the control loop and in each of the lockstep's processes.

``LeanExecutor`` does the same work with less Python:

* the entity lists, their handles (held entered, as rclpy's executor holds them during its wait, so that
  none is freed under the wait) and the ``rcl`` wait set are built once and rebuilt only when the
  executor is told that something changed: ``Node.create_*``/``destroy_*`` call ``executor.wake()``
  (node.py ``_wake_executor``), ``add_node``/``remove_node`` here;
* a wake-up takes every ready entity in the order rclpy's executor yields them (timers, subscriptions,
  guard conditions, clients, services), each subscription's whole queue at once, then the waitables (rclpy
  takes those first; here they are QoS events, and a message on the loop's path should not wait for them),
  and calls the callbacks directly (no Task, no coroutine) unless a callback is a coroutine function,
  which goes to a ``Task`` as rclpy does;
* the executor's guard condition wakes it for tasks (futures' done callbacks, ``create_task``) and for
  changes; tasks run as rclpy runs them, oldest first.

Entities whose callback group refuses execution (``Executor.can_execute``: ``ros_node.NeverExecuted``)
are left out of the wait set, as rclpy leaves them out. Single-threaded: a mutually exclusive group
cannot be entered twice here, so groups are asked once per rebuild, not per callback.

ROS glue like ros_node.py (this module imports rclpy); nothing here knows about a node of the suite.
"""
from __future__ import annotations

import inspect
import os
from contextlib import ExitStack

from rclpy.exceptions import InvalidHandle
from rclpy.executors import (ConditionReachedException, Executor, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor, TimeoutObject)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.utilities import timeout_sec_to_nsec


def _drain(entity, take, empty):
    """What ``take()`` gives, under ``entity``'s handle, until ``empty(got)``; stops at an entity destroyed
    meanwhile (shutdown)."""
    while True:
        try:
            with entity.handle:
                got = take()
        except InvalidHandle:
            return
        if empty(got):
            return
        yield got


def take_queued(sub, raw: bool = False):
    """Every message ``sub``'s queue holds now, oldest first, as (msg, MessageInfo dict); ``take_message``
    is what rclpy's executor itself calls (executors.py, _take_subscription). The executor's takes, the
    hot path's, and the passes of the recorder and the mission client over their NeverExecuted topics."""
    return _drain(sub, lambda: sub.handle.take_message(sub.msg_type, raw), lambda got: got is None)


class _Plan:
    """One wait set and the entities it waits on: what a wake-up needs, built by ``LeanExecutor._plan``."""

    __slots__ = ("stack", "ws", "waitables", "sub_handles", "timer_handles", "client_handles", "service_handles",
                 "guard_handles", "by_sub", "by_timer", "by_client", "by_service", "by_guard",
                 "serve")    # (entity kind, pointer -> entity, what takes it), after the timers, in rclpy's order


class LeanExecutor(Executor):
    """rclpy's single-threaded executor without the per-wake-up rebuild (module docstring)."""

    def __init__(self, *, context=None) -> None:
        super().__init__(context=context)
        self._plan_ = None
        self._stale = True
        self.wakes = 0          # wait-set wake-ups (tests, benchmarks)
        self.rebuilds = 0       # wait sets built
        self.on_woke = None     # called right after each wait returns (tools/pose_path_timing.py)

    # --- what changes the wait set -------------------------------------------------------------
    def wake(self) -> None:
        self._stale = True
        super().wake()

    def add_node(self, node) -> bool:
        self._stale = True
        return super().add_node(node)

    def remove_node(self, node) -> None:
        super().remove_node(node)
        self._release()      # its handles are no longer held here: destroy_node() frees them now

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        done = super().shutdown(timeout_sec)
        self._release()
        return done

    def _release(self) -> None:
        self._stale = True
        plan, self._plan_ = self._plan_, None
        if plan is not None:
            plan.stack.close()

    def _plan(self) -> _Plan:
        self._release()
        self._stale = False
        self.rebuilds += 1
        p = _Plan()
        p.stack = stack = ExitStack()
        nodes = self.get_nodes()

        def held(entities, handle_of=lambda e: e.handle):
            out = []
            for e in entities:
                if not self.can_execute(e):
                    continue
                try:
                    stack.enter_context(handle_of(e))
                except InvalidHandle:       # destroyed meanwhile
                    continue
                out.append(e)
            return out
        # pointer -> entity, for what the wait reports ready
        p.by_sub = {s.handle.pointer: s for s in held(s for n in nodes for s in n.subscriptions)}
        p.by_timer = {t.handle.pointer: t for t in held(t for n in nodes for t in n.timers)}
        p.by_client = {c.handle.pointer: c for c in held(c for n in nodes for c in n.clients)}
        p.by_service = {s.handle.pointer: s for s in held(s for n in nodes for s in n.services)}
        p.by_guard = {g.handle.pointer: g for g in held(g for n in nodes for g in n.guards)}
        p.waitables = held((w for n in nodes for w in n.waitables), handle_of=lambda w: w)
        own = [g for g in (self._guard, self._sigint_gc) if g is not None]
        for g in own:
            stack.enter_context(g.handle)
        stack.enter_context(self._context.handle)
        counts = [len(p.by_sub), len(p.by_guard) + len(own), len(p.by_timer), len(p.by_client), len(p.by_service), 0]
        for w in p.waitables:
            n = w.get_num_entities()
            counts[0] += n.num_subscriptions
            counts[1] += n.num_guard_conditions
            counts[2] += n.num_timers
            counts[3] += n.num_clients
            counts[4] += n.num_services
            counts[5] += n.num_events
        p.ws = _rclpy.WaitSet(*counts, self._context.handle)
        p.sub_handles = [s.handle for s in p.by_sub.values()]
        p.timer_handles = [t.handle for t in p.by_timer.values()]
        p.client_handles = [c.handle for c in p.by_client.values()]
        p.service_handles = [s.handle for s in p.by_service.values()]
        p.guard_handles = [g.handle for g in p.by_guard.values()] + [g.handle for g in own]
        p.serve = (("subscription", p.by_sub, self._take_all), ("guard_condition", p.by_guard, self._on_guard),
                   ("client", p.by_client, self._take_responses), ("service", p.by_service, self._serve))
        self._plan_ = p
        return p

    # --- spinning ---------------------------------------------------------------------------------
    def spin_once(self, timeout_sec: float | None = None) -> None:
        self._spin_once_impl(timeout_sec)

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        future.add_done_callback(lambda _: self.wake_for_task())
        self._spin_once_impl(timeout_sec, future.done)

    def wake_for_task(self) -> None:
        """Wake the wait without a rebuild (a future done, a task added)."""
        if self._guard:
            self._guard.trigger()

    def _spin_once_impl(self, timeout_sec=None, condition=None) -> None:
        try:
            self._wake_once(timeout_sec, condition)
        except (ShutdownException, ConditionReachedException):
            pass

    def _wake_once(self, timeout_sec, condition) -> None:
        if self._is_shutdown:
            raise ShutdownException()
        if self._tasks:     # rclpy runs the tasks in progress before each wait (a coroutine polled per wake-up)
            self._run_tasks()
        if condition is not None and condition():
            raise ConditionReachedException()
        p = self._plan_ if not self._stale and self._plan_ is not None else self._plan()
        ws = p.ws
        ws.clear_entities()
        for h in p.sub_handles:
            ws.add_subscription(h)
        for h in p.client_handles:
            ws.add_client(h)
        for h in p.service_handles:
            ws.add_service(h)
        for h in p.timer_handles:
            ws.add_timer(h)
        for h in p.guard_handles:
            ws.add_guard_condition(h)
        for w in p.waitables:
            w.add_to_wait_set(ws)
        ws.wait(timeout_sec_to_nsec(timeout_sec.timeout if isinstance(timeout_sec, TimeoutObject) else timeout_sec))
        self.wakes += 1
        if self.on_woke is not None:
            self.on_woke()
        if self._is_shutdown or not self._context.ok():
            # The handles go back now: a process whose spin ends here and exits without remove_node/shutdown
            # would otherwise tear rclpy down with them held (seen: "terminate called without an active
            # exception" at the exit of a node SIGTERMed in spin()).
            self._release()
            raise ShutdownException() if self._is_shutdown else ExternalShutdownException()
        for ptr in ws.get_ready_entities("timer"):
            t = p.by_timer.get(ptr)
            if t is None:
                continue
            try:
                with t.handle:
                    if not t.handle.is_timer_ready():      # rclpy's workaround for rcl and cancelled timers
                        continue
                    t.handle.call_timer()
            except InvalidHandle:
                continue
            self._run(t.callback)
        for kind, by_pointer, serve in p.serve:
            for ptr in ws.get_ready_entities(kind):
                entity = by_pointer.get(ptr)
                if entity is not None:
                    serve(entity)
        # QoS events (incompatible QoS or type: warnings) last, not first as rclpy has them: a message on the
        # loop's path does not wait for their Python is_ready (~30 us for the controller's 8, cold)
        for w in p.waitables:
            if w.is_ready(ws):
                self._run(w.execute, w.take_data())
        if self._tasks:
            self._run_tasks()

    # --- taking ---------------------------------------------------------------------------------
    def _take_all(self, sub) -> None:
        info = sub._callback_type is not Subscription.CallbackType.MessageOnly
        for got in take_queued(sub, sub.raw):
            if info:
                self._run(sub.callback, *got)
            else:
                self._run(sub.callback, got[0])

    def _on_guard(self, gc) -> None:
        gc._executor_triggered = False
        if gc.callback is not None:
            self._run(gc.callback)

    def _take_responses(self, client) -> None:
        for header, response in _drain(client, lambda: client.handle.take_response(client.srv_type.Response),
                                       lambda got: got[0] is None):
            try:
                future = client.get_pending_request(header.request_id.sequence_number)
            except KeyError:        # cancelled
                continue
            future._set_executor(self)
            future.set_result(response)

    def _serve(self, srv) -> None:
        for request, header in _drain(srv, lambda: srv.handle.service_take_request(srv.srv_type.Request),
                                      lambda got: got[1] is None):
            if inspect.iscoroutinefunction(srv.callback):
                async def answer(request=request, header=header, srv=srv):
                    srv.send_response(await srv.callback(request, srv.srv_type.Response()), header)
                self.create_task(answer)
            else:
                srv.send_response(srv.callback(request, srv.srv_type.Response()), header)

    def _run(self, fn, *args) -> None:
        """A callback now; a coroutine function as a task (rclpy's await_or_execute)."""
        if inspect.iscoroutinefunction(fn):
            self.create_task(fn, *args)
            return
        r = fn(*args)
        if inspect.iscoroutine(r):     # a waitable's execute(): async def, normally done in one step
            try:
                r.send(None)
            except StopIteration:
                return
            self.create_task(r)        # it awaited something: the task resumes it

    def _run_tasks(self) -> None:
        with self._tasks_lock:
            tasks = list(self._tasks)
        for task, _entity, _node in tasks:
            if not task.executing() and not task.done():
                task()
                if task.exception() is not None:
                    raise task.exception()
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done() and not t[0].cancelled()]


EXECUTOR_ENV = "QUAD_ROS_EXECUTOR"
EXECUTORS = ("lean", "rclpy")


def make_executor(context=None) -> Executor:
    """The suite's executor: ``LeanExecutor``; ``QUAD_ROS_EXECUTOR=rclpy`` gives rclpy's
    ``SingleThreadedExecutor`` instead (for measuring one against the other on the same build)."""
    kind = os.environ.get(EXECUTOR_ENV, "lean")
    if kind == "lean":
        return LeanExecutor(context=context)
    if kind == "rclpy":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"{EXECUTOR_ENV} = {kind!r}: expected one of {', '.join(EXECUTORS)}")
