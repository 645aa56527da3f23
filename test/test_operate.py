"""Operating apo_ros the way ROS 2 users run nodes (issue 11): separate terminals on one graph,
the managed (lifecycle) observer, live parameters and a gains swap, the reset service, clean
Ctrl-C, help. Everything over real DDS, nodes in their own processes."""
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from std_srvs.srv import Trigger

from apo_ros.cli.commands import COMMANDS
from apo_ros.ros.collector import Collector
from apo_ros.ros.observer_node import INACTIVE
from conftest import ROOT
from rosharness import require_network_rule, ros_test

GAINS = ROOT / "config" / "circuit_apo.yaml"
PIPO = ROOT / "config" / "circuit_pipo.yaml"
APO_ROS = [str(Path(sys.executable).with_name("apo_ros"))]
TRACEBACK = re.compile(r"Traceback|FATAL|Exception in")

FAULT_E2 = {"duration": 8.0, "seed": 3,
            "inputs": {"e1": [{"sine": {"amplitude": 12.0, "omega": 2.5}}], "e2": [{"constant": 5.0}]},
            "faults": {"e2": [{"start": 2.0, "end": 100.0, "gain": 0.25}]},
            "theta": {"theta1": [{"sine": {"amplitude": 0.5, "omega": 0.7}}], "theta2": [{"constant": 0.3}]},
            "disturbance": {"amplitude": 1.0}}


# ---------------------------------------------------------------------------------------------
# several terminals, one graph


def _wrapped(args, env, log):
    """One 'terminal': tools/netns.sh CMD, as the README shows it."""
    return subprocess.Popen([str(ROOT / "tools" / "netns.sh"), *map(str, args)], env=env, cwd=ROOT,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(p, sig=signal.SIGINT, timeout=20):
    if p.poll() is None:
        os.killpg(p.pid, sig)
        try:
            return p.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return p.returncode


def test_separate_terminals_share_one_graph_and_record_from_the_first_sample(tmp_path):
    """The README's walkthrough as separate wrapper invocations: observer, record, plant (waiting
    for both), each its own `tools/netns.sh` call; they meet, and the bag holds every sample of the
    plant, from its first one, and an estimate for each."""
    require_network_rule()
    env = dict(os.environ, APO_NETNS_NAME=f"apo_test_{os.getpid()}", ROS_LOG_DIR=str(tmp_path / "log"))
    env.pop("APO_NETNS", None)
    bag = tmp_path / "run1"
    logs = {k: open(tmp_path / f"{k}.log", "w") for k in ("observer", "record", "plant")}
    procs = []
    try:
        procs.append(_wrapped([*APO_ROS, "observer", "--ros-args", "--params-file", GAINS, "-r", "__ns:=/walk"],
                              env, logs["observer"]))
        procs.append(_wrapped([*APO_ROS, "record", "-o", bag, "--namespace", "/walk"], env, logs["record"]))
        time.sleep(2.0)  # both up (the plant would wait for them anyway)
        # start_delay 2 s: the recorder's own f_hat reader must match the observer too (discovered
        # by its 0.5 s scan; in one CI run it matched 0.53 s into the plant's samples)
        plant = _wrapped([*APO_ROS, "plant", "--ros-args", "-r", "__ns:=/walk", "-p", "wait_for_subscribers:=2",
                          "-p", "rate:=200.0", "-p", "duration:=3.0", "-p", "start_delay:=2.0"], env, logs["plant"])
        assert plant.wait(60) == 0, (tmp_path / "plant.log").read_text()
        time.sleep(1.0)
        assert _stop(procs[1]) == 0, (tmp_path / "record.log").read_text()
    finally:
        for p in procs:
            _stop(p)
        subprocess.run([str(ROOT / "tools" / "netns.sh"), "--delete"], env=env, timeout=30)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    for topic in ("u", "y", "theta", "x", "f", "f_hat"):
        assert counts.get(f"/walk/{topic}") == 600, (topic, counts)  # every sample, the first included
    from apo_ros.io.bag import BagReader
    from apo_ros.io.cdr import decode_joint_state

    stamps = [decode_joint_state(m.data)[0] for m in BagReader(bag).messages(["/walk/u"])]
    plant_log = (tmp_path / "plant.log").read_text()
    first = int(re.search(r"first sample stamp (\d+)", plant_log).group(1))
    assert stamps[0] == first and len(set(stamps)) == 600


def test_record_says_when_nothing_matched_and_fails(tmp_path):
    with ros_test(tmp_path) as rt:
        p = subprocess.run([*APO_ROS, "record", "-o", tmp_path / "empty", "--duration", "4"], env=rt.env,
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 1
        assert "warning: record: nothing received after 3 s" in p.stderr and "nothing was recorded" in p.stderr
        p = subprocess.run([*APO_ROS, "record", "-o", tmp_path / "empty2", "--duration", "1", "--allow-empty"],
                           env=rt.env, capture_output=True, text=True, timeout=60)
        assert p.returncode == 0 and not TRACEBACK.search(p.stderr)


# ---------------------------------------------------------------------------------------------
# services and parameters over DDS


class Client:
    """Calls services of the observer in namespace ``ns`` from a node of the test."""

    def __init__(self, rt, ns):
        self.rt, self.ns = rt, ns
        self.node = rt.add(Node("operator", context=rt.context))

    def call(self, srv_type, name, request, timeout=20.0):
        cli = self.node.create_client(srv_type, f"{self.ns}/observer/{name}")
        self.rt.spin_until(lambda: cli.service_is_ready(), timeout, f"the {name} service")
        fut = cli.call_async(request)
        self.rt.spin_until(fut.done, timeout, f"the {name} response")
        self.node.destroy_client(cli)
        return fut.result()

    def state(self) -> int:
        return self.call(GetState, "get_state", GetState.Request()).current_state.id

    def transition(self, tid) -> bool:
        return self.call(ChangeState, "change_state", ChangeState.Request(transition=Transition(id=tid))).success

    def set(self, **params):
        req = SetParameters.Request()
        for name, value in params.items():
            name = name.replace("__", ".")
            if isinstance(value, bool):
                pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
            elif isinstance(value, str):
                pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
            elif isinstance(value, float):
                pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
            elif isinstance(value, int):
                pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
            else:
                pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=list(value))
            req.parameters.append(ParameterMsg(name=name, value=pv))
        return self.call(SetParameters, "set_parameters", req).results


def test_lifecycle_observer_through_every_transition(tmp_path):
    """The managed observer over DDS (lifecycle_msgs ChangeState/GetState): a failing configure
    (bad gains) leaves it unconfigured and running; then configure, activate (estimates),
    deactivate (silent), activate again, cleanup, shutdown (the process exits 0)."""
    bad = tmp_path / "bad.yaml"
    doc = yaml.safe_load(GAINS.read_text())
    doc["/**"]["ros__parameters"]["T2"].pop("data")
    bad.write_text(yaml.safe_dump(doc))
    sc = tmp_path / "sc.yaml"
    sc.write_text(yaml.safe_dump(dict(FAULT_E2, duration=30.0, rate=200.0)))
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/lc", topics=("f_hat",), context=rt.context))
        obs = rt.observer(bad, "/lc", ["-p", "lifecycle:=true"])
        op = Client(rt, "/lc")
        assert op.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert not op.transition(Transition.TRANSITION_CONFIGURE)
        assert op.state() == State.PRIMARY_STATE_UNCONFIGURED and obs.running()
        rt.spin_until(lambda: any("configure failed" in d.message and "T2.data" in d.message for d in col.diagnostics),
                      10, "the failed configure on /diagnostics")
        assert "configure failed" in obs.output() and "T2.data" in obs.output()
        assert all(r.successful for r in op.set(gains_file=str(GAINS)))
        assert op.transition(Transition.TRANSITION_CONFIGURE) and op.state() == State.PRIMARY_STATE_INACTIVE
        plant = rt.plant("/lc", {"scenario": str(sc)})
        rt.spin_for(2.0)
        assert col.counts["f_hat"] == 0  # inactive: nothing published
        assert op.transition(Transition.TRANSITION_ACTIVATE) and op.state() == State.PRIMARY_STATE_ACTIVE
        rt.spin_until(lambda: col.counts["f_hat"] > 200, 20, "estimates once active")
        n_diag = len(col.diagnostics)
        assert op.transition(Transition.TRANSITION_DEACTIVATE) and op.state() == State.PRIMARY_STATE_INACTIVE
        rt.spin_for(0.5)
        n = col.counts["f_hat"]
        rt.spin_for(1.5)
        assert col.counts["f_hat"] == n and plant.running()  # silent while the plant runs on
        inactive = [d for d in col.diagnostics[n_diag:] if d.message == INACTIVE]
        assert len(inactive) >= 3 and all(d.level == 0 for d in inactive)  # at once, then every 0.5 s
        assert op.transition(Transition.TRANSITION_ACTIVATE)
        rt.spin_until(lambda: col.counts["f_hat"] > n + 100, 20, "estimates again")
        assert op.transition(Transition.TRANSITION_DEACTIVATE) and op.transition(Transition.TRANSITION_CLEANUP)
        assert op.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert op.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert obs.wait(10) == 0
        out = obs.output()
        assert not TRACEBACK.search(out), out
        plant.stop()


def _flags_after(col, k_from):
    """(stamps, thresholds, flags) from fault_state for stamps >= k_from."""
    keys = sorted(k for k in col.fault_state if k >= k_from)
    return keys, np.array([col.fault_state[k][0] for k in keys]), np.array([col.fault_state[k][1] for k in keys])


def test_live_parameters_and_a_gains_swap_at_500_hz_drop_nothing(tmp_path):
    """While the plant runs at 500 Hz: detection.threshold changes act from the next sample (the
    flags follow), bad values and observer-defining parameters are refused naming the parameter,
    a bad gains file changes nothing, a good one is swapped in; not one sample is dropped."""
    sc = tmp_path / "sc.yaml"
    # 500 Hz for 20 s (was 1 kHz for 8 s): on a slower 2-core machine (2026-12-22) the refused
    # changes below took longer than the plant's 8 s, and at 1 kHz the observer fell behind while
    # it answered them and the middleware dropped 7 920 of 20 000 samples (never repaired: the
    # plant had left)
    sc.write_text(yaml.safe_dump(dict(FAULT_E2, rate=500.0, duration=20.0)))
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/live", topics=("f_hat", "fault_state"), context=rt.context))
        obs = rt.observer(GAINS, "/live")
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the observer")
        op = Client(rt, "/live")
        plant = rt.plant("/live", {"scenario": str(sc), "wait_for_subscribers": 1})
        rt.spin_until(lambda: col.counts["f_hat"] >= 1750, 30, "3.5 s of estimates (e2 faulty since 2 s)")
        assert col.latest("fault_state") is not None
        # refused, each naming the parameter; nothing changes
        for change, needle in ((dict(detection__threshold=[-1.0, 0.3]), "detection.threshold"),
                               (dict(detection__threshold=[float("nan"), 0.3]), "detection.threshold"),
                               (dict(detection__threshold=[0.3]), "detection.threshold"),
                               (dict(detection__hold_time=-0.1), "detection.hold_time"),
                               (dict(detection__release_ratio="high"), "detection.release_ratio"),
                               (dict(S__data=[0.0] * 9), "S.data"),
                               (dict(observer__discretization="exact"), "observer.discretization"),
                               (dict(executor="single"), "executor"),
                               (dict(gains_file=str(tmp_path / "missing.yaml")), "missing.yaml"),
                               (dict(gains_file=str(ROOT / "config" / "circuit3_apo.yaml")), "does not fit")):
            res = op.set(**change)
            assert not res[0].successful and needle in res[0].reason, (change, res[0].reason)
        # a high threshold: every flag falls (after the hold time); a low one: e2 flagged at once
        def with_threshold(value):  # fault_state samples since k_high that carry this threshold
            th = _flags_after(col, k_high)[1]
            return int(np.all(th == value, axis=1).sum()) if th.ndim == 2 else 0

        k_high = max(col.samples["f_hat"])
        assert op.set(detection__threshold=[100.0, 100.0])[0].successful
        rt.spin_until(lambda: with_threshold(100.0) > 1000, 20, "1000 samples with the high threshold", poll=0.2)
        k_low = max(col.samples["f_hat"])
        assert op.set(detection__threshold=[0.05, 0.05])[0].successful
        rt.spin_until(lambda: with_threshold(0.05) > 200, 20, "200 samples with the low threshold", poll=0.2)
        keys, th, fl = _flags_after(col, k_high)
        high = np.flatnonzero(np.all(th == 100.0, axis=1))
        low = np.flatnonzero(np.all(th == 0.05, axis=1))
        assert high.size > 500 and low.size > 200
        assert not fl[high[-1]].any()  # fallen
        assert fl[low[0], 1] == 1.0 and not fl[low, 0].any()  # e2 from the first sample with the new threshold
        assert keys[low[0]] > k_low
        # gains swapped to the PIPO at a sample boundary: estimates continue
        n_before = col.counts["f_hat"]
        assert op.set(gains_file=str(PIPO))[0].successful
        rt.spin_until(lambda: not plant.running(), 60, "the plant")
        rt.spin_until(lambda: col.counts["f_hat"] >= 10000, 20, "every estimate")  # the observer may be behind
        rt.spin_for(0.5)
        assert col.counts["f_hat"] > n_before + 1000
        assert "gains swapped" in obs.output()
        last = col.diagnostics[-1].values
        assert int(last["missing"]) == 0 and int(last["rejected"]) == 0
        assert col.counts["f_hat"] == 10000 == len(col.samples["f_hat"])  # not one sample dropped
        assert obs.stop() == 0, obs.output()[-4000:]
        assert not TRACEBACK.search(obs.output())


def test_unchanged_values_are_accepted_and_every_parameter_is_described(tmp_path):
    """What `ros2 param load` of a dump or of the running gains file does: every value set again
    as it is is accepted, also of a read-only parameter; a read-only one that would change is
    refused with the reason. DescribeParameters (`ros2 param describe`) gives each parameter its
    meaning, unit, range and read-only flag from the tables in apo_ros/ros/params.py."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters

    with ros_test(tmp_path) as rt:
        obs = rt.observer(GAINS, "/par")
        rt.spin_until(lambda: "observer ready" in obs.output(), 60, "the observer")
        op = Client(rt, "/par")
        # a service answers a client whose reply reader it has matched: the first call right after a
        # node's start lost its reply once under a full run (20 s without it)
        rt.spin_for(1.0)
        names = ["qos.depth", "observer.discretization", "S.data", "detection.warmup", "design.date", "dims.n"]
        got = op.call(GetParameters, "get_parameters", GetParameters.Request(names=names)).values
        same = SetParameters.Request(parameters=[ParameterMsg(name=n, value=v) for n, v in zip(names, got)])
        results = op.call(SetParameters, "set_parameters", same).results
        assert [r.successful for r in results] == [True] * len(names), [r.reason for r in results]
        refused = op.set(qos__depth=100, S__data=[0.0] * 9)
        assert "parameter 'qos.depth': cannot change on a running node" in refused[0].reason
        assert "parameter 'S.data': defines the observer" in refused[1].reason
        desc = {d.name: d for d in op.call(DescribeParameters, "describe_parameters",
                                           DescribeParameters.Request(names=names)).descriptors}
        assert obs.stop() == 0
    q = desc["qos.depth"]
    assert q.read_only and q.description.startswith("KEEP_LAST depth") and "unit: messages" in q.additional_constraints
    assert (q.integer_range[0].from_value, q.integer_range[0].to_value) == (1, 100000)
    w = desc["detection.warmup"]
    assert not w.read_only and w.floating_point_range[0].from_value == 0.0 and "unit: s" in w.additional_constraints
    assert desc["S.data"].read_only and desc["S.data"].description == "from the gains file: residual matrix S (29)"
    assert desc["observer.discretization"].additional_constraints.startswith("'vertex' or 'exact'")
    assert desc["design.date"].read_only and desc["dims.n"].read_only


def test_reset_service_restarts_the_estimator(tmp_path):
    sc = tmp_path / "sc.yaml"
    sc.write_text(yaml.safe_dump(dict(FAULT_E2, rate=200.0, duration=6.0)))
    with ros_test(tmp_path) as rt:
        col = rt.add(Collector("/rs", topics=("f_hat",), context=rt.context))
        obs = rt.observer(GAINS, "/rs")
        rt.spin_until(lambda: col.matched(["f_hat"]), 30, "the observer")
        op = Client(rt, "/rs")
        rt.plant("/rs", {"scenario": str(sc), "wait_for_subscribers": 1})
        rt.spin_until(lambda: col.counts["f_hat"] >= 400, 30, "estimates")
        before = int(col.diagnostics[-1].values["resets"])
        res = op.call(Trigger, "reset", Trigger.Request())
        assert res.success and "restarted" in res.message
        rt.spin_until(lambda: any("~/reset" in d.message or "~/reset" in d.values.get("recent_events", "")
                                  for d in col.diagnostics), 10, "the reset on /diagnostics")
        rt.spin_for(0.5)
        assert int(col.diagnostics[-1].values["resets"]) == before + 1
        assert obs.running()


# ---------------------------------------------------------------------------------------------
# clean Ctrl-C


def test_sigint_and_sigterm_end_every_node_cleanly(tmp_path):
    """20 rounds: plant (1 kHz or 4 kHz), observer (plain or managed), recorder, player, demo;
    each stopped by SIGINT or SIGTERM while messages flow: exit code 0 and nothing on stderr
    matching Traceback|FATAL|Exception in. Two rounds run at a time (each in a domain of its
    own): one at a time, this test kept 0.9 of the 2 cores busy (111 CPU s in 123 s)."""
    require_network_rule()
    from concurrent.futures import ThreadPoolExecutor

    from apo_ros.ros.launch import NodeProcess, ros_env

    rounds = 20
    ready = {"observer": "observer ready", "plant": "first sample stamp", "record": "recording /s/f_hat",
             "play": "playing "}

    def node_round(k):
        rate = 1000.0 if k % 2 == 0 else 4000.0
        sig = signal.SIGINT if (k // 2) % 2 == 0 else signal.SIGTERM
        env = ros_env(200 + k, str(tmp_path / f"log{k}"))
        d = tmp_path / f"r{k}"
        d.mkdir()
        managed = k % 3 == 0
        procs = {
            "observer": NodeProcess("apo_ros.ros.observer_node", ["--params-file", str(GAINS), "-r", "__ns:=/s"]
                                    + (["-p", "lifecycle:=true"] if managed else []), env, 60, d / "observer.log"),
            "plant": NodeProcess("apo_ros.ros.plant_node", ["-r", "__ns:=/s", "-p", f"rate:={rate}",
                                                            "-p", "duration:=-1.0"], env, 60, d / "plant.log"),
            "record": NodeProcess("apo_ros.ros.recorder", [], env, 60, d / "record.log",
                                  args=["-o", str(d / "bag"), "--namespace", "/s"]),
            "play": NodeProcess("apo_ros.ros.player", [], env, 60, d / "play.log",
                                args=[str(ROOT / "bags" / "paper_circuit"), "--loop", "--rate", "4.0"]),
        }
        if managed:  # the managed observer: configure and activate it from here
            lc = subprocess.Popen([sys.executable, "-c", _LIFECYCLE_UP, "/s"], env=env)
            assert lc.wait(40) == 0, "the managed observer did not configure and activate"
        end = time.monotonic() + 40
        while time.monotonic() < end and not all(ready[n] in p.output() for n, p in procs.items()):
            time.sleep(0.1)
        assert all(ready[n] in p.output() for n, p in procs.items()), {n: p.output()[-500:] for n, p in procs.items()}
        time.sleep(0.5)  # busy: the plant publishes, the observer estimates, the recorder writes
        for name, p in procs.items():
            p.proc.send_signal(sig)
        failed = []
        for name, p in procs.items():
            code = p.wait(15)
            err = TRACEBACK.search(p.output())
            if code != 0 or err or p.killed:
                failed.append((k, name, sig.name, rate, code, p.output()[-1500:]))
        return failed

    def demo_round(k):  # the demo: plant and observer as its own processes, status line, metrics
        sig = signal.SIGINT if k % 2 == 0 else signal.SIGTERM
        env = ros_env(150 + k, str(tmp_path / f"dlog{k}"))  # domain ids stay <= 232
        with open(tmp_path / f"demo{k}.log", "w") as fh:
            p = subprocess.Popen([*APO_ROS, "demo", "--rate", "1000", "--duration", "30", "--logs",
                                  str(tmp_path / f"demo{k}")], env=env, stdout=fh, stderr=subprocess.STDOUT)
        end = time.monotonic() + 30
        while ("samples" not in (tmp_path / f"demo{k}.log").read_text() and time.monotonic() < end
               and p.poll() is None):
            time.sleep(0.1)
        p.send_signal(sig)
        try:
            code = p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            code = "hung"
        out = (tmp_path / f"demo{k}.log").read_text()
        if code != 0 or TRACEBACK.search(out) or "interrupted after" not in out:
            return [(k, "demo", sig.name, 1000, code, out[-1500:])]
        return []

    with ThreadPoolExecutor(2) as pool:  # two rounds at a time, node and demo rounds interleaved
        tasks = [pool.submit(fn, k) for k in range(rounds) for fn in (node_round, demo_round)]
        failures = [f for t in tasks for f in t.result()]
    assert not failures, failures[:3]


_LIFECYCLE_UP = """
import sys, time, rclpy
from rclpy.node import Node
from lifecycle_msgs.srv import ChangeState
from lifecycle_msgs.msg import Transition
rclpy.init()
n = Node("lc_up")
cli = n.create_client(ChangeState, sys.argv[1] + "/observer/change_state")
for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
    assert cli.wait_for_service(timeout_sec=20)
    f = cli.call_async(ChangeState.Request(transition=Transition(id=tid)))
    rclpy.spin_until_future_complete(n, f, timeout_sec=20)
    assert f.result().success
n.destroy_node()
rclpy.shutdown()
"""


# ---------------------------------------------------------------------------------------------
# help


def _help(*args):
    return subprocess.run([*APO_ROS, *args], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, ROS_DOMAIN_ID="0"))


def test_help_lists_every_command_and_a_typo_names_the_closest():
    p = _help("--help")
    assert p.returncode == 0
    for name, (_, _, summary) in COMMANDS.items():
        assert f"  {name}" in p.stdout and summary in p.stdout
    p = _help("desgin")
    assert p.returncode == 2 and "unknown command 'desgin'" in p.stderr and "did you mean 'design'" in p.stderr
    p = _help()
    assert p.returncode == 2 and "usage" in p.stderr


@pytest.mark.parametrize("node", ["plant", "observer"])
def test_node_help_lists_the_parameters_without_starting_ros(node):
    from apo_ros.ros.params import NODES

    t0 = time.monotonic()
    p = _help(node, "--help")
    assert p.returncode == 0 and time.monotonic() - t0 < 20
    own, runtime = NODES[node]
    for par in own + runtime:
        assert f"  {par.name} ({par.type_name}, default {par.default_text()}" in p.stdout, par.name
    assert "observer ready" not in p.stdout + p.stderr and "plant 'circuit'" not in p.stdout + p.stderr


def _parsers():
    import importlib

    out = {}
    for name, (module, function, _) in COMMANDS.items():
        mod = importlib.import_module(module)
        make = getattr(mod, function.replace("_entry", "_parser"), None) if function.endswith("_entry") and \
            function != "entry" else getattr(mod, "parser", None)
        if make is not None:
            out[name] = make()
    return out


def test_every_option_of_every_command_has_help_with_its_default():
    parsers = _parsers()
    assert set(parsers) == set(COMMANDS) - {"plant", "observer"}  # the nodes: test above
    for name, ap in parsers.items():
        import argparse

        assert ap.formatter_class is argparse.ArgumentDefaultsHelpFormatter, name
        for action in ap._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help and action.help.strip(), (name, action.dest)
        p = _help(name, "--help")
        assert p.returncode == 0, (name, p.stderr)
        for action in ap._actions:
            if action.option_strings and action.default not in (None, False, argparse.SUPPRESS):
                assert "(default:" in ap.format_help(), name


def test_recover_leaves_a_complete_bag_alone(tmp_path):
    bag = tmp_path / "ref"
    shutil.copytree(ROOT / "bags" / "paper_circuit", bag)
    before = {f.name: f.read_bytes() for f in bag.iterdir()}
    p = _help("recover", str(bag))
    assert p.returncode == 0 and "nothing changed" in p.stdout
    assert {f.name: f.read_bytes() for f in bag.iterdir()} == before
