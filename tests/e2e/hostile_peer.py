"""A second publisher on a running graph's topics, as a lab's misconfigured second machine or a careless
peer on the same ROS domain would be: every kind of malformed frame, point and target, and a well-formed
second EEG/EMG source with a sample counter of its own. Run as its own process (node /intruder):

    python tests/e2e/hostile_peer.py SECONDS

It prints one JSON line: how many of each kind it sent per topic.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np


def _frame(first, n, names, *, rate=500.0, unit="uV", data=None, flagged=(), sid=0xBAD5EED, frame_id=""):
    from bci_common.ros_common import array_to_neuroframe

    arr = np.random.default_rng(first % 1000).normal(0, 10, (n, len(names))).astype(np.float32) if data is None else data
    msg = array_to_neuroframe(arr, first_sample=first, sampling_rate=500.0, channel_names=names, unit=unit,
                              stamp_ns=time.time_ns(), frame_id=frame_id, stream_id=sid)
    msg.sampling_rate = float(rate)
    if flagged is not None:
        msg.flagged_samples = list(flagged)
    return msg


def malformed(names: list, k: int) -> dict:
    """The malformed frames of one round, by the reason a subscriber must give."""
    bad_len = _frame(k, 10, names)
    bad_len.data = bad_len.data[:-7]
    huge_n = _frame(k, 10, names)
    huge_n.n_samples = 2 ** 31
    nan = _frame(k, 10, names, data=np.full((10, len(names)), np.nan, np.float32), flagged=None)
    nan.flagged_samples = []
    return {"data_length": [bad_len, huge_n], "no_channels": [_frame(k, 10, [])],
            "rate": [_frame(k, 10, names, rate=r) for r in (0.0, float("nan"), -500.0)],
            "unflagged_nonfinite": [nan], "flagged_rows": [_frame(k, 10, names, flagged=[10, 99])],
            "first_sample_range": [_frame(2 ** 63 - 5, 10, names)],
            "foreign_source": [_frame(k, 0, names)]}  # an empty frame: well formed, of another source


def _points(k: int):
    from bci_interfaces.msg import HandEstimate
    from geometry_msgs.msg import PointStamped

    out = []
    for frame, v in (("way_eeg_gal", float("nan")), ("somewhere_else", 0.1)):
        h = HandEstimate()
        h.header.frame_id = frame
        for p in (h.index, h.thumb, h.midpoint):
            p.x, p.y, p.z = v, 0.2, 0.3
        h.window_first_sample, h.window_last_sample = 50 * k, 50 * k + 249
        h.model_id = "intruder-decoder"
        t = PointStamped()
        t.header.frame_id, t.point.x, t.point.y, t.point.z = frame, v, 0.2, 0.3
        out.append((h, t))
    return out


def main(seconds: float) -> dict:
    import rclpy
    from bci_data.dataset import EEG_CHANNELS, EMG_CHANNELS, KIN_POSITION_COLUMNS
    from bci_interfaces.msg import HandEstimate, NeuroFrame
    from geometry_msgs.msg import PointStamped

    from bci_common.graph import SENSOR_STREAM_CHANNELS
    from bci_common.qos import RESULT_QOS, SIGNAL_PUB_QOS

    rclpy.init()
    node = rclpy.create_node("intruder")
    topics = {"eeg/raw": list(EEG_CHANNELS), "emg/raw": list(EMG_CHANNELS), "sensors/grasp": list(SENSOR_STREAM_CHANNELS),
              "kinematics/true": list(KIN_POSITION_COLUMNS)}
    pubs = {t: node.create_publisher(NeuroFrame, t, SIGNAL_PUB_QOS) for t in topics}
    hand_pub = node.create_publisher(HandEstimate, "decoder/hand", RESULT_QOS)
    target_pub = node.create_publisher(PointStamped, "copilot/target", RESULT_QOS)
    sent = {t: {} for t in list(topics) + ["decoder/hand", "copilot/target"]}
    deadline = time.monotonic() + 10.0  # discovery: until the graph's subscribers of /eeg/raw have matched it
    while pubs["eeg/raw"].get_subscription_count() < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    t0, k, own = time.monotonic(), 0, 0
    while time.monotonic() - t0 < seconds:
        for t, names in topics.items():
            for reason, msgs in malformed(names, 10 * k).items():
                for m in msgs:
                    pubs[t].publish(m)
                sent[t][reason] = sent[t].get(reason, 0) + len(msgs)
            # a well-formed second source, its own counter from 0 (the real one is far on by now), and one in
            # another unit
            unit = "uV" if t in ("eeg/raw", "emg/raw") else "SI"
            frame_id = "" if t in ("eeg/raw", "emg/raw") else "way_eeg_gal"
            pubs[t].publish(_frame(own, 10, names, unit=unit, frame_id=frame_id))
            pubs[t].publish(_frame(own, 10, names, unit="V", frame_id=frame_id, sid=0xBAD5EED + 1))
            sent[t]["foreign_source"] = sent[t].get("foreign_source", 0) + 2
        for h, tgt in _points(k):
            hand_pub.publish(h)
            target_pub.publish(tgt)
        sent["decoder/hand"]["invalid"] = sent["decoder/hand"].get("invalid", 0) + 2
        sent["copilot/target"]["invalid"] = sent["copilot/target"].get("invalid", 0) + 2
        if k in (20, 30):  # frames longer than any may be: 2 MB (16,384 samples x 32 channels), then 25 MB
            pubs["eeg/raw"].publish(_frame(0, 16_384 if k == 5 else 200_000, topics["eeg/raw"]))
            sent["eeg/raw"]["too_long"] = sent["eeg/raw"].get("too_long", 0) + 1
        own += 10
        k += 1
        time.sleep(0.05)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.shutdown()
    return sent


if __name__ == "__main__":
    print(json.dumps(main(float(sys.argv[1]))), flush=True)
