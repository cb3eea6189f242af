"""The client benchmark runs and reports what docs/benchmarks.md records (no timing is
asserted: figures on this VM vary by ±20 %)."""
import json
import os
import subprocess
import sys

import pytest


def bench(*args):
    out = subprocess.run([sys.executable, "-m", "cpggym.bench", *args], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_paired_benchmark_reports_ratios_and_the_split_of_a_step():
    r = json.loads(bench("--rounds", "2", "--steps", "40", "--json"))
    for preset in ("bioloid8-arm", "bioloid18-rods4"):
        x = r["single"][preset]
        assert len(x["ratio_per_round"]) == 2
        assert x["client_over_in_process"] > 0 and x["server_compute_us"] > 0 and x["in_process_step_us"] > 0
    assert set(r["step_many_bioloid8_arm"]) == {"1", "4", "16"}


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2, reason="needs 2 CPUs")
def test_the_default_link_is_the_owner_pipe_and_zeromq_can_be_chosen():
    assert json.loads(bench("--rounds", "1", "--steps", "20", "--json"))["link"] == "owner pipe"
    assert json.loads(bench("--rounds", "1", "--steps", "20", "--transport", "zmq", "--json"))["link"] == "ZeroMQ"


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2, reason="needs 2 CPUs")
def test_the_links_comparison_runs():
    r = json.loads(bench("--ab", "--rounds", "2", "--steps", "40", "--json"))
    for preset in ("bioloid8-arm", "bioloid18-rods4"):
        assert r[preset]["pinned_cpu"] in os.sched_getaffinity(0)
        links = r[preset]["over_in_process"]
        assert set(links) == {"pipe, pinned", "zmq, pinned", "zmq, spinning"}
        assert all(v > 0 for v in links.values())
