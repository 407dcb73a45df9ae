"""A single-threaded rclpy executor that costs little per wake-up: :class:`LeanExecutor`.

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` gathers every entity of every node, enters each
handle, sums the counts, builds a new wait set and fills it, on every wake-up; then each callback it runs
triggers its guard condition twice, so the next wait returns at once with nothing to do and the whole wait
set is built again. On a 2-core VM that is about a millisecond of CPU per message taken, which for a node
taking a few hundred messages a second is most of what it spends (the graph's nodes spent about half of
their CPU there at 1x). :class:`LeanExecutor` runs the same callbacks the same way, in one thread:

- the entity lists, the entered handles and the wait set are built once, and again only when the guard
  condition that rclpy triggers on any change (an entity created or destroyed, a node added, a task, a
  shutdown) fires; each wake-up only clears the wait set, adds the handles and waits;
- running a callback triggers nothing, so no empty wake-up follows it;
- a subscription with several messages waiting gives up to ``max_take`` of them per wake-up (a backlog
  after a burst costs one wait, not one per message);
- the QoS event handlers (incompatible QoS, lost messages, deadline, liveliness: rclpy's warnings) are
  in the wait set once every ``event_poll_s`` instead of on every wake-up (their status stays set until
  taken, so a warning comes at most that much later), and on the wait after one that returned with
  nothing ready: an endpoint that matched or went raises its reader's or writer's status, which wakes
  every wait until the event is taken (a busy loop of thousands of wake-ups a second, else); every other
  waitable, every timer, service, client and guard condition is waited on every time.

Ordering within a wake-up is rclpy's: timers, then subscriptions, guard conditions, clients and services,
then waitables. Callbacks that are coroutine functions run as tasks, as rclpy runs them. An exception in a
callback leaves ``spin`` (as it leaves rclpy's), so :func:`bci_common.node.run_node` reports it.
"""
from __future__ import annotations

import inspect
import time
from contextlib import ExitStack
from typing import Optional

from rclpy.event_handler import EventHandler
from rclpy.executors import ExternalShutdownException, Executor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.task import Task
from rclpy.waitable import NumberOfEntities

__all__ = ["LeanExecutor"]

_InvalidHandle = getattr(_rclpy, "InvalidHandle", Exception)


class LeanExecutor(Executor):
    """Single-threaded executor with a wait set rebuilt only when the entities change (see the module).

    Parameters
    ----------
    context : the rclpy context (the default one if None)
    event_poll_s : float
        s between two waits that include the QoS event handlers
    max_take : int
        messages taken from one subscription per wake-up at most
    """

    def __init__(self, *, context=None, event_poll_s: float = 0.5, max_take: int = 8):
        self._sigint_gc = None  # (rclpy's __del__ reads it, also when this raises before super().__init__)
        if not event_poll_s > 0 or int(max_take) < 1:
            raise ValueError(f"event_poll_s ({event_poll_s}) must be > 0 and max_take ({max_take}) >= 1")
        super().__init__(context=context)
        self.event_poll_s = float(event_poll_s)
        self.max_take = int(max_take)
        self._stale = True
        self._stack: Optional[ExitStack] = None
        self._ws = None
        self._next_event_poll = 0.0
        self._spinning = False
        self.wakeups = 0  # waits that returned (for benchmarks)
        self.empty_wakeups = 0  # of which with nothing ready
        self.rebuilds = 0

    # --- entities -----------------------------------------------------------------------------
    def wake(self) -> None:
        """Something changed (an entity, a node, a task, shutdown): rebuild before the next wait."""
        self._stale = True
        super().wake()

    def _release(self) -> None:
        if self._stack is not None:
            self._stack.close()
            self._stack = None

    def _build(self) -> None:
        self._stale = False  # first: a change while this runs (another thread) makes it stale again
        self._release()
        self.rebuilds += 1
        stack = ExitStack()
        subs, timers, clients, services, guards, waitables, events = [], [], [], [], [], [], []

        def entered(handle) -> bool:
            try:
                stack.enter_context(handle)
                return True
            except _InvalidHandle:  # destroyed meanwhile
                return False

        for node in self.get_nodes():
            subs += [s for s in node.subscriptions if entered(s.handle)]
            timers += [t for t in node.timers if entered(t.handle)]
            clients += [c for c in node.clients if entered(c.handle)]
            services += [s for s in node.services if entered(s.handle)]
            guards += [g for g in node.guards if entered(g.handle)]
            for wt in node.waitables:
                if entered(wt):
                    (events if isinstance(wt, EventHandler) else waitables).append(wt)
        own = [g for g in (self._guard, self._sigint_gc) if g is not None and entered(g.handle)]
        stack.enter_context(self._context.handle)
        count = NumberOfEntities(len(subs), len(guards) + len(own), len(timers), len(clients), len(services))
        for wt in waitables + events:
            count += wt.get_num_entities()
        self._ws = _rclpy.WaitSet(count.num_subscriptions, count.num_guard_conditions, count.num_timers,
                                  count.num_clients, count.num_services, count.num_events, self._context.handle)
        self._subs = [(s, s.handle, s.handle.pointer, s._callback_type is Subscription.CallbackType.MessageOnly)
                      for s in subs]
        self._timers = [(t, t.handle, t.handle.pointer) for t in timers]
        self._clients = [(c, c.handle, c.handle.pointer) for c in clients]
        self._services = [(s, s.handle, s.handle.pointer) for s in services]
        self._guards = [(g, g.handle, g.handle.pointer) for g in guards]
        self._own_guards = [g.handle for g in own]
        self._waitables, self._events = waitables, events
        self._stack = stack

    # --- running ------------------------------------------------------------------------------
    def _call(self, callback, *args) -> None:
        if inspect.iscoroutinefunction(callback):
            self.create_task(callback, *args)
        else:
            callback(*args)

    def _run_coroutine(self, coro) -> None:
        """A waitable's execute(): run to its end when it does not wait, else as a task."""
        try:
            coro.send(None)
        except StopIteration:
            return
        task = Task(coro, executor=self)  # it waits on a future: a task resumes it on later wake-ups
        with self._tasks_lock:
            self._tasks.append((task, None, None))

    def _run_tasks(self) -> None:
        with self._tasks_lock:
            tasks = [t[0] for t in self._tasks]
        if not tasks:
            return
        for task in tasks:
            if not task.done():
                task()
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done()]
        for task in tasks:
            if task.done() and task.exception() is not None:
                raise task.exception()

    def spin(self) -> None:
        """Execute callbacks until shutdown."""
        self._spinning = True
        try:
            while self._context.ok() and not self._is_shutdown:
                self.spin_once()
        finally:
            self._spinning = False
            self._release()

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        """One wait (as :meth:`spin_once`); rclpy's ``spin_until_future_complete`` calls this, having made
        the future wake the executor when it completes."""
        self.spin_once(getattr(timeout_sec, "timeout", timeout_sec))

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait for work (at most ``timeout_sec``; None: until there is some) and do all that is ready."""
        if self._is_shutdown:
            return
        if self._stale:
            self._build()
        ws = self._ws
        ws.clear_entities()
        for _, h, _, _ in self._subs:
            ws.add_subscription(h)
        for _, h, _ in self._clients:
            ws.add_client(h)
        for _, h, _ in self._services:
            ws.add_service(h)
        for _, h, _ in self._timers:
            ws.add_timer(h)
        for _, h, _ in self._guards:
            ws.add_guard_condition(h)
        for h in self._own_guards:
            ws.add_guard_condition(h)
        for wt in self._waitables:
            wt.add_to_wait_set(ws)
        now = time.monotonic()
        poll = now >= self._next_event_poll
        if poll:
            for ev in self._events:
                ev.add_to_wait_set(ws)
            self._next_event_poll = now + self.event_poll_s
        timeout_ns = -1 if timeout_sec is None or timeout_sec < 0 else int(timeout_sec * 1e9)
        if self._events and not poll:  # the events are seen within event_poll_s even when nothing else comes
            cap = max(0, int((self._next_event_poll - now) * 1e9))
            timeout_ns = cap if timeout_ns < 0 else min(timeout_ns, cap)
        ws.wait(timeout_ns)
        self.wakeups += 1
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        with self._work_tracker:
            ready = self._dispatch(ws, poll)
        if not ready:
            # a wait that returned with nothing ready: a QoS event's status is pending (a matched or
            # unmatched endpoint raises the subscription's or publisher's status condition, which wakes the
            # wait until the event is taken; measured: ~18,000 empty wake-ups a second, for up to
            # event_poll_s after each change of the graph): the next wait takes the events
            self.empty_wakeups += 1
            self._next_event_poll = 0.0
        self._run_tasks()

    def _dispatch(self, ws, poll: bool) -> bool:
        """Run what is ready; False when nothing was."""
        timers_ready = ws.get_ready_entities("timer")
        subs_ready = ws.get_ready_entities("subscription")
        guards_ready = ws.get_ready_entities("guard_condition")
        clients_ready = ws.get_ready_entities("client")
        services_ready = ws.get_ready_entities("service")
        ready_waitables = [wt for wt in self._waitables if wt.is_ready(ws)]
        if poll:
            ready_waitables += [ev for ev in self._events if ev.is_ready(ws)]
        if not (timers_ready or subs_ready or guards_ready or clients_ready or services_ready or ready_waitables):
            return False
        if timers_ready:
            for tmr, h, ptr in self._timers:
                if ptr in timers_ready and h.is_timer_ready():  # (rcl may report a cancelled timer ready)
                    h.call_timer()
                    self._call(tmr.callback)
        if subs_ready:
            for sub, h, ptr, message_only in self._subs:
                if ptr not in subs_ready:
                    continue
                for _ in range(self.max_take):
                    info = h.take_message(sub.msg_type, sub.raw)
                    if info is None:
                        break
                    if message_only:
                        self._call(sub.callback, info[0])
                    else:
                        self._call(sub.callback, *info)
        if guards_ready:
            for gc, h, ptr in self._guards:
                if ptr in guards_ready and gc.callback is not None:
                    self._call(gc.callback)
        if clients_ready:
            for client, h, ptr in self._clients:
                if ptr not in clients_ready:
                    continue
                header, response = h.take_response(client.srv_type.Response)
                if header is None:
                    continue
                try:
                    future = client.get_pending_request(header.request_id.sequence_number)
                except KeyError:  # the request was cancelled
                    continue
                future._set_executor(self)
                future.set_result(response)
        if services_ready:
            for srv, h, ptr in self._services:
                if ptr not in services_ready:
                    continue
                request, header = h.service_take_request(srv.srv_type.Request)
                if header is None:
                    continue
                if inspect.iscoroutinefunction(srv.callback):
                    async def respond(srv=srv, request=request, header=header):
                        srv.send_response(await srv.callback(request, srv.srv_type.Response()), header)
                    self.create_task(respond)
                else:
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        for wt in ready_waitables:
            data = wt.take_data()
            for future in getattr(wt, "_futures", ()):
                future._set_executor(self)
            self._run_coroutine(wt.execute(data))
        return True

    def shutdown(self, timeout_sec: Optional[float] = None) -> bool:
        """Stop (as rclpy's executors do); the handles are let go by ``spin`` as it returns, or here when
        nothing spins (never under a wait in progress)."""
        done = super().shutdown(timeout_sec)
        if not self._spinning:
            self._release()
        return done
