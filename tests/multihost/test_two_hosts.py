"""Acquisition on one host, decoding on another: two network namespaces joined by a veth pair.

Host a runs the source (`--nodes source --no-monitor`), host b the decoder, copilot and simulator with
the monitor, which waits for the whole graph across the link, starts the replay and reports. One run
covers both: every window decoded across the link, and the link cut for 2 s mid-run (one graph start
fewer for a 2-core CI machine; benchmarks/hosts_benchmark.py measures the two apart).
"""
from __future__ import annotations

import json
import time

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(420)]


def _start_pair(two_hosts, graph_env, runs, tmp_path, *common):
    domain = ["--domain-id", graph_env["ROS_DOMAIN_ID"], "--network"]
    src = runs(["--nodes", "source", "--no-monitor", *domain, *common], graph_env, tmp_path / "a", host=two_hosts.a)
    rest = runs(["--nodes", "decoder,copilot,sim", *domain, *common], graph_env, tmp_path / "b", host=two_hosts.b)
    return src, rest


def test_source_on_one_host_graph_on_the_other_and_the_link_cut_for_two_seconds(two_hosts, graph_env, runs, tmp_path):
    src, rest = _start_pair(two_hosts, graph_env, runs, tmp_path, "--lifts", "1", "--speed", "1")
    rest.wait_for(r"/eeg_source/start: started", 240)
    sent_before = two_hosts.bytes_sent(two_hosts.a)
    time.sleep(2.0)
    two_hosts.set_link(False)
    cut_at = time.time()
    time.sleep(2.0)
    two_hosts.set_link(True)
    restored_at = time.time()
    assert rest.wait(300) == 0, rest.text[-4000:]
    assert src.wait(60) == 0, src.text[-3000:]
    sent = two_hosts.bytes_sent(two_hosts.a) - sent_before
    rep = json.loads((tmp_path / "b" / "report.json").read_text())
    c, lo = rep["counts"], rep["losses"]
    assert not rep["node_failures"], rep["node_failures"]
    assert "graph up" in rest.text and "/eeg_source/start: started" in rest.text
    assert rep["hosts"] == dict(nodes_here=["decoder", "copilot", "sim"], monitor_here=True, discovery="network")
    assert "this host ran decoder, copilot, sim and the monitor" in (tmp_path / "b" / "report.txt").read_text()
    # the stream went over the link that was cut (not through shared memory): at least its EEG payload
    assert sent > 0.5 * c["eeg_samples"] * 32 * 4, f"{sent} bytes over the link for {c['eeg_samples']} samples"
    # whatever was lost is counted alike by the monitor and the decoder, and every window the
    # stream still held was decoded and judged
    assert lo["eeg_samples_lost"] == lo["decoder_eeg_samples_missing"]
    assert lo["gaps_seen_by_monitor"] == lo["decoder_gaps"]
    assert c["windows_decoded"] == c["windows_expected"] and c["verdicts"] == c["windows_decoded"]
    silence_s, resumed_at = rep["stream"]["longest_silence_s"], rep["stream"]["longest_silence_ended_wall_s"]
    lat = rep["latency"]["source_to_decoder"]
    assert lat["n"] == c["windows_decoded"] and lat["p50_ms"] > 0 and lat["p99_ms"] >= lat["p50_ms"]
    assert silence_s >= 1.0 and cut_at < resumed_at, "the monitor saw no pause of the stream over the cut"
    print(json.dumps(dict(cut_s=restored_at - cut_at, stream_pause_s=silence_s,
                          resumed_after_restore_s=resumed_at - restored_at, link_bytes=sent,
                          eeg_samples=c["eeg_samples"], samples_lost=lo["eeg_samples_lost"], gaps=rep["gaps"],
                          latency=rep["latency"]["source_to_decoder"])))
