"""The whole graph in a namespace: every node started with ``-r __ns:=/lab_a`` (as ``ros2 launch`` with a
namespace, or two graphs on one domain, would), one lift replayed end to end; every topic of the graph lives
under the namespace and nothing is published on the root names."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(900)]

NS = "/lab_a"


def _node(procs, name: str, module: str, env: dict, *params: str) -> subprocess.Popen:
    args = [sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={NS}"]
    for p in params:
        args += ["-p", p]
    return procs.start(name, args, env=env)


def _graph_log(procs) -> str:
    return "\n".join(f"[{name}] {line}" for name in ("replay", "decoder", "copilot", "sim")
                     for line in procs.lines.get(name, []))


def _subscriber_nodes(node, topic: str) -> set[str]:
    return {f"{i.node_namespace}/{i.node_name}" for i in node.get_subscriptions_info_by_topic(topic)}


def test_whole_graph_runs_in_a_namespace(prepared_env, ros_domain, node_processes):
    import rclpy
    from std_srvs.srv import Trigger

    from bci_common.graph import TOPICS
    from bci_common.ros_common import RESULT_QOS, STATE_QOS
    from bci_interfaces.msg import CopilotVerdict, HandEstimate
    from sensor_msgs.msg import JointState

    env = dict(prepared_env, ROS_DOMAIN_ID=str(ros_domain))
    # the prepared default stand-in and models, passed to the nodes explicitly
    where = subprocess.run([sys.executable, "-c", "from bci_data.standin import default_dataset as s; "
                            "from bci_learning.default_models import ensure_default_decoder as d; "
                            "from copilot_node.default_models import ensure_default_copilot as c; "
                            "print(s()); print(d(progress=False)); print(c(progress=False))"],
                           env=env, capture_output=True, text=True, timeout=600)
    assert where.returncode == 0, where.stderr[-3000:]
    data, decoder_ck, copilot_ck = where.stdout.split()[-3:]
    np_ = node_processes
    procs = {
        "replay": _node(np_, "replay", "eeg_source_node.replay_node", env, f"data_folder:={data}", "participant:=1",
                        "series:=[1]", "lifts:=[1]", "speed:=1.0", "start_paused:=true", "wait_for_subscribers:=2",
                        "publish_clock:=false"),
        "decoder": _node(np_, "decoder", "decoder_node.decoder_node", env, f"checkpoint:={decoder_ck}"),
        "copilot": _node(np_, "copilot", "copilot_node.copilot_node", env, f"checkpoint:={copilot_ck}",
                         f"decoder_checkpoint:={decoder_ck}"),
        "sim": _node(np_, "sim", "mujoco_sim_node.mujoco_sim_node", env),
    }
    rclpy.init()
    node = rclpy.create_node("namespace_test")
    got = {"hand": [], "verdict": [], "joints": []}
    node.create_subscription(HandEstimate, f"{NS}/{TOPICS['hand']}", got["hand"].append, RESULT_QOS)
    node.create_subscription(CopilotVerdict, f"{NS}/{TOPICS['verdict']}", got["verdict"].append, RESULT_QOS)
    node.create_subscription(JointState, f"{NS}/{TOPICS['joint_states']}", got["joints"].append, STATE_QOS)

    seen: set[str] = set()  # every topic name seen while the graph ran (a topic goes when its nodes exit)

    def spin_until(cond, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not cond():
            rclpy.spin_once(node, timeout_sec=0.1)
            seen.update(name for name, _ in node.get_topic_names_and_types())
            dead = [k for k, p in procs.items() if p.poll() not in (None, 0)]
            assert not dead, f"{dead} died:\n" + _graph_log(np_)[-4000:]
        return cond()

    try:
        want = {f"{NS}/{TOPICS['eeg']}": {f"{NS}/decoder_node", f"{NS}/copilot_node"},
                f"{NS}/{TOPICS['hand']}": {f"{NS}/copilot_node", f"{NS}/mujoco_sim_node"},
                f"{NS}/{TOPICS['target']}": {f"{NS}/mujoco_sim_node"}}
        assert spin_until(lambda: all(n <= _subscriber_nodes(node, t) for t, n in want.items()), 600.0), \
            "the namespaced graph did not come up:\n" + _graph_log(np_)[-4000:]
        # the replay waits until its publishers have matched the decoder and the copilot (and whatever its
        # view of the graph shows); the decoder's /decoder/hand writer matches the copilot on its own time:
        # on a loaded machine a point published before that would reach the copilot never
        time.sleep(2.0)
        client = node.create_client(Trigger, f"{NS}/replay_node/start")
        assert client.wait_for_service(timeout_sec=30.0), "no start service under the namespace"
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
        assert future.result() is not None and future.result().success
        assert spin_until(lambda: procs["replay"].poll() == 0, 300.0), "the replay did not finish"
        assert spin_until(lambda: got["hand"] and len(got["verdict"]) == len(got["hand"]) and got["joints"], 60.0), \
            (f"{len(got['hand'])} hands, {len(got['verdict'])} verdicts, {len(got['joints'])} joint states\n"
             + _graph_log(np_)[-3000:])
        spin_until(lambda: False, 1.0)  # anything late arrives now
        assert len(got["hand"]) > 20 and len(got["verdict"]) == len(got["hand"])
        names = seen
        graph = {t for k, t in TOPICS.items() if k != "clock"}
        missing = sorted(f"{NS}/{t}" for t in graph if f"{NS}/{t}" not in names)
        assert not missing, f"not under the namespace: {missing}; topics: {sorted(names)}"
        at_root = sorted(f"/{t}" for t in TOPICS.values() if f"/{t}" in names)
        assert not at_root, f"published outside the namespace: {at_root}"
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        np_.stop(timeout_s=20)
