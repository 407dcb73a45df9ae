"""The executor every node of the graph spins in (bci_common.executor.LeanExecutor): it must run what
rclpy's executor runs (messages in order, timers, services and clients, entities made while it spins, QoS
event warnings, coroutines, errors, shutdown), with one wake-up per message instead of two."""
from __future__ import annotations

import contextlib
import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from bci_common.executor import LeanExecutor
from bci_common.node import make_executor


@pytest.fixture
def ctx(ros_domain):
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    if context.ok():
        rclpy.shutdown(context=context)


def _spin_in_thread(ex):
    """``ex.spin()`` started in a thread: (the thread, the list its error goes into)."""
    errors = []

    def run():
        try:
            ex.spin()
        except Exception as e:
            errors.append(e)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, errors


@contextlib.contextmanager
def _spinning(ex):
    """``ex.spin()`` in a thread for the block; then shut down, and the thread must end without error."""
    thread, errors = _spin_in_thread(ex)
    try:
        yield
    finally:
        ex.shutdown(timeout_sec=2.0)
        thread.join(5.0)
    assert not thread.is_alive(), "spin did not return after shutdown"
    assert not errors, errors


def _until(cond, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_messages_timers_services_and_a_subscription_made_while_spinning(ctx):
    node = rclpy.create_node("lean_receiver", context=ctx)
    talker = rclpy.create_node("lean_talker", context=ctx)
    pub = talker.create_publisher(Int32, "numbers", 100)
    got, ticks, late = [], [], []
    node.create_subscription(Int32, "numbers", lambda m: got.append(m.data), 100)
    node.create_timer(0.02, lambda: ticks.append(time.monotonic()))
    node.create_service(Trigger, "poke", lambda req, res: (setattr(res, "success", True),
                                                           setattr(res, "message", "poked"), res)[-1])
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    with _spinning(ex):
        assert _until(lambda: pub.get_subscription_count() >= 1)
        for i in range(80):  # a burst within the queue's depth (taken max_take at a time) ...
            pub.publish(Int32(data=i))
        for i in range(80, 100):  # ... then one at a time
            pub.publish(Int32(data=i))
            time.sleep(0.005)
        assert _until(lambda: len(got) == 100), f"{len(got)} of 100 messages taken"
        assert got == list(range(100)), "messages out of order or repeated"
        t0 = len(ticks)
        time.sleep(1.0)
        # a timer never taken would fire on every wake-up (hundreds); a loaded machine delays some ticks
        assert 20 <= len(ticks) - t0 <= 60, f"a 50 Hz timer fired {len(ticks) - t0} times in 1 s"

        # a subscription created while the executor waits is waited on from then on
        node.create_subscription(Int32, "later", lambda m: late.append(m.data), 10)
        pub2 = talker.create_publisher(Int32, "later", 10)
        assert _until(lambda: pub2.get_subscription_count() >= 1)
        pub2.publish(Int32(data=7))
        assert _until(lambda: late == [7]), f"the new subscription got {late}"

        # a service the executor serves, called by a client on a stock rclpy executor
        client = talker.create_client(Trigger, "poke")
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        stock = SingleThreadedExecutor(context=ctx)
        stock.add_node(talker)
        stock.spin_until_future_complete(future, timeout_sec=10.0)
        stock.shutdown()
        assert future.done() and future.result().success and future.result().message == "poked"
    node.destroy_node()
    talker.destroy_node()


def test_a_client_on_the_lean_executor_gets_its_response(ctx):
    server = rclpy.create_node("lean_server", context=ctx)
    server.create_service(Trigger, "ask", lambda req, res: (setattr(res, "success", True), res)[-1])
    sex = LeanExecutor(context=ctx)
    sex.add_node(server)
    asker = rclpy.create_node("lean_asker", context=ctx)
    with _spinning(sex):
        client = asker.create_client(Trigger, "ask")
        assert client.wait_for_service(timeout_sec=10.0)
        ex = LeanExecutor(context=ctx)
        ex.add_node(asker)
        future = client.call_async(Trigger.Request())
        ex.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done() and future.result().success
        ex.shutdown()
    asker.destroy_node()
    server.destroy_node()


def test_one_wakeup_per_message_not_two(ctx):
    """rclpy's executor triggers its guard condition after every callback and wakes again for nothing;
    this one wakes once per message (plus its event polls, one per event_poll_s)."""
    node = rclpy.create_node("lean_counter", context=ctx)
    talker = rclpy.create_node("lean_counter_talker", context=ctx)
    pub = talker.create_publisher(Int32, "count", 10)
    got = []
    node.create_subscription(Int32, "count", lambda m: got.append(m.data), 10)
    ex = LeanExecutor(context=ctx, event_poll_s=0.5)
    ex.add_node(node)
    with _spinning(ex):
        assert _until(lambda: pub.get_subscription_count() >= 1)
        time.sleep(0.3)
        w0, t0 = ex.wakeups, time.monotonic()
        n = 40
        for i in range(n):
            pub.publish(Int32(data=i))
            time.sleep(0.02)
        assert _until(lambda: len(got) == n)
        polls = (time.monotonic() - t0) / 0.5 + 2
        woke = ex.wakeups - w0
        assert woke <= n + polls, f"{woke} wake-ups for {n} messages (at most {n} + {polls:.0f} event polls)"
    node.destroy_node()
    talker.destroy_node()


def test_an_endpoint_matched_or_gone_costs_a_few_wakeups_not_a_busy_loop(ctx):
    """A subscription with a matched-event callback (every node's, through bci_common.matching): a publisher
    that appears or goes raises the reader's status, which wakes every wait until the event is taken; the
    executor takes it on the next wait, so the node neither spins (thousands of empty wake-ups a second
    for up to event_poll_s, before) nor misses the match."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    node = rclpy.create_node("lean_matched", context=ctx)
    talker = rclpy.create_node("lean_matched_talker", context=ctx)
    matched = []
    node.create_subscription(Int32, "matched", lambda m: None, 10,
                             event_callbacks=SubscriptionEventCallbacks(matched=lambda i: matched.append(i.current_count)))
    ex = LeanExecutor(context=ctx, event_poll_s=2.0)
    ex.add_node(node)
    with _spinning(ex):
        time.sleep(0.3)
        w0 = ex.wakeups
        pub = talker.create_publisher(Int32, "matched", 10)
        assert _until(lambda: 1 in matched, 5.0), f"the match was not reported: {matched}"
        time.sleep(1.0)
        woke = ex.wakeups - w0
        assert woke < 50, f"{woke} wake-ups in the second after a publisher matched, with nothing to take"
        w0 = ex.wakeups
        talker.destroy_publisher(pub)
        assert _until(lambda: matched[-1] == 0, 5.0), f"the publisher's end was not reported: {matched}"
        time.sleep(1.0)
        woke = ex.wakeups - w0
        assert woke < 50, f"{woke} wake-ups in the second after a publisher went, with nothing to take"
        assert ex.empty_wakeups >= 1
    node.destroy_node()
    talker.destroy_node()


def test_incompatible_qos_is_still_reported(ctx):
    """The QoS event handlers are polled, not dropped: an incompatible publisher still reaches the
    subscription's event callback (rclpy's "incompatible QoS" warning)."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    node = rclpy.create_node("lean_qos", context=ctx)
    talker = rclpy.create_node("lean_qos_talker", context=ctx)
    events = []
    node.create_subscription(Int32, "qos", lambda m: None,
                             QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE),
                             event_callbacks=SubscriptionEventCallbacks(incompatible_qos=events.append))
    ex = LeanExecutor(context=ctx, event_poll_s=0.2)
    ex.add_node(node)
    with _spinning(ex):
        talker.create_publisher(Int32, "qos", QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
        assert _until(lambda: len(events) >= 1, 10.0), "no incompatible-QoS event reached the callback"
        assert events[0].total_count >= 1
    node.destroy_node()
    talker.destroy_node()


def test_a_coroutine_callback_and_a_failing_callback(ctx):
    node = rclpy.create_node("lean_async", context=ctx)
    talker = rclpy.create_node("lean_async_talker", context=ctx)
    pub = talker.create_publisher(Int32, "a", 10)
    done = []

    async def on_msg(msg):
        done.append(msg.data)

    node.create_subscription(Int32, "a", on_msg, 10)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    assert _until(lambda: pub.get_subscription_count() >= 1)
    pub.publish(Int32(data=5))
    deadline = time.monotonic() + 10.0
    while not done and time.monotonic() < deadline:
        ex.spin_once(0.1)
    assert done == [5]

    def boom(msg):
        raise RuntimeError(f"bad message {msg.data}")

    node.create_subscription(Int32, "b", boom, 10)
    pub_b = talker.create_publisher(Int32, "b", 10)
    assert _until(lambda: pub_b.get_subscription_count() >= 1)
    pub_b.publish(Int32(data=9))
    with pytest.raises(RuntimeError, match="bad message 9"):
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            ex.spin_once(0.1)
    ex.shutdown()
    node.destroy_node()
    talker.destroy_node()


def test_context_shutdown_ends_spin(ctx):
    """A node that ends itself (the replay shuts its context down from its own thread) leaves spin."""
    from rclpy.executors import ExternalShutdownException

    node = rclpy.create_node("lean_end", context=ctx)
    node.create_timer(0.05, lambda: None)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    thread, errors = _spin_in_thread(ex)
    time.sleep(0.3)
    rclpy.shutdown(context=ctx)
    thread.join(5.0)
    assert not thread.is_alive(), "spin did not return after the context shut down"
    assert all(isinstance(e, ExternalShutdownException) for e in errors), errors


def test_make_executor_choice(monkeypatch):
    monkeypatch.delenv("BCI_EXECUTOR", raising=False)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        monkeypatch.setenv("BCI_EXECUTOR", "rclpy")
        assert isinstance(make_executor(context=ctx), SingleThreadedExecutor)
        monkeypatch.delenv("BCI_EXECUTOR")
        assert isinstance(make_executor(context=ctx), LeanExecutor)
        monkeypatch.setenv("BCI_EXECUTOR", "fast")
        with pytest.raises(ValueError, match="BCI_EXECUTOR='fast': expected 'lean' or 'rclpy'"):
            make_executor(context=ctx)
    finally:
        rclpy.shutdown(context=ctx)
    with pytest.raises(ValueError, match="max_take"):
        LeanExecutor(max_take=0)
