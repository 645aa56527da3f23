"""``apo_ros view``: the Foxglove WebSocket view of the live topics and of bags, checked with a
client nobody here wrote - the official protocol client (npm @foxglove/ws-protocol) decoding by
the advertised schemas (@foxglove/rosmsg + @foxglove/rosmsg2-serialization), run by Node.js
(tools/view_client, installed by tools/setup.sh) - and the shipped layout checked against the
schemas and a real bag. Every process runs under the network rule; the servers bind to loopback."""
from __future__ import annotations

import hashlib
import json
import math
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from apo_ros.io.bag import BagReader, message_definition
from apo_ros.ros.launch import NodeProcess, ros_env
from conftest import ROOT
from rosharness import require_network_rule, ros_test

GAINS = ROOT / "config" / "circuit_apo.yaml"
BAG = ROOT / "bags" / "paper_circuit"
CLIENT = ROOT / "tools" / "view_client"
PORT_LINE = re.compile(r"on ws://127\.0\.0\.1:(\d+)")


_STARTED: list[subprocess.Popen] = []  # every process a test here started: killed at its end whatever happened


@pytest.fixture(autouse=True)
def _kill_leftovers():
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.kill()
            p.wait()


class ViewClient:
    """The Node.js client (tools/view_client/client.mjs) as a process: its JSON-line events are
    collected by a thread; commands go to its stdin. Killed after ``timeout`` s whatever happens."""

    def __init__(self, port: int, *args: str, timeout: float = 120.0):
        if not (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir() or not shutil.which("node"):
            pytest.fail("the Foxglove protocol client is not installed: run tools/setup.sh (needs Node.js 20 and npm)")
        self.proc = subprocess.Popen(["node", str(CLIENT / "client.mjs"), "--url", f"ws://127.0.0.1:{port}", *args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        _STARTED.append(self.proc)
        self.events: list[dict] = []
        self.by_kind: dict[str, list[dict]] = {}  # the same events by kind: a wait scans only its own kind
        self.lock = threading.Lock()
        self.new = queue.Queue()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.deadline = time.monotonic() + timeout
        threading.Thread(target=self._watch, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                ev = {"ev": "unparsed", "line": line}
            with self.lock:
                self.events.append(ev)
                self.by_kind.setdefault(ev.get("ev"), []).append(ev)
            self.new.put(None)

    def _watch(self) -> None:
        while self.proc.poll() is None:
            if time.monotonic() > self.deadline:
                self.proc.kill()
            time.sleep(0.1)

    def send(self, **cmd) -> None:
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()

    def of(self, kind: str, **match) -> list[dict]:
        with self.lock:
            return [e for e in self.by_kind.get(kind, ()) if all(e.get(k) == v for k, v in match.items())]

    def wait_for(self, cond, timeout: float, what: str):
        end = time.monotonic() + timeout
        while True:
            got = cond()
            if got:
                return got
            if time.monotonic() > end:
                with self.lock:
                    kinds = Counter((e["ev"], e.get("topic")) for e in self.events)
                    last = [e for e in self.events if e["ev"] != "msg"][-8:]
                raise AssertionError(f"timed out after {timeout} s waiting for {what}; events: {dict(kinds)}; "
                                     f"last: {last}")
            try:  # woken by the next event, then at most every 20 ms (a check per message would be quadratic)
                self.new.get(timeout=0.05)
                time.sleep(0.02)
                while True:
                    self.new.get_nowait()
            except queue.Empty:
                pass

    def quiet(self, seconds: float) -> int:
        """Wait until no event has come for ``seconds``; returns the number of events then."""
        while True:
            n = len(self.events)
            time.sleep(seconds)
            if len(self.events) == n:
                return n

    def close(self, timeout: float = 15.0) -> list[dict]:
        if self.proc.poll() is None:
            try:
                self.send(op="close")
                self.proc.stdin.close()
            except (BrokenPipeError, ValueError):
                pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.reader.join(5)
        return self.of("counts")


def start_view(args: list[str], env: dict, log: Path, timeout: float = 120.0) -> tuple[NodeProcess, int]:
    """``apo_ros view ARGS --port 0`` as a process; returns it and the port it took."""
    p = NodeProcess("apo_ros", [], env, timeout, log, args=["view", *args, "--port", "0"])
    end = time.monotonic() + 30
    while not (m := PORT_LINE.search(p.output())):
        assert p.running(), f"view ended early:\n{p.output()}"
        assert time.monotonic() < end, f"view did not start:\n{p.output()}"
        time.sleep(0.05)
    return p, int(m.group(1))


def bag_reference(folder: Path) -> list[tuple[str, int, str]]:
    """(topic, log time, sha1 of the CDR bytes) of every message, in log-time order, read by an
    independent reader (rosbags)."""
    from rosbags.rosbag2 import Reader

    with Reader(folder) as r:
        out = [(c.topic, t, hashlib.sha1(raw).hexdigest()) for c, t, raw in r.messages()]
    return sorted(out, key=lambda m: m[1])


def msgs(client: ViewClient, conn: int = 0) -> list[tuple[str, int, str]]:
    return [(e["topic"], int(e["t"]), e["sha"]) for e in client.of("msg", conn=conn)]


@pytest.fixture(scope="module")
def reference():
    return bag_reference(BAG)


# ----------------------------------------------------------------------------------------------
# live

# A plain rclpy subscriber in its own process (the test process is busy reading the Foxglove
# client): JointState messages by stamp, written out as JSON at SIGINT.
PLAIN_SUBSCRIBER = """
import json, sys
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from apo_ros.ros.messages import VECTOR_QOS

topic, out = sys.argv[1], sys.argv[2]
rclpy.init()
node = Node("plain_subscriber")
got = {}
sub = node.create_subscription(JointState, topic, lambda m: got.__setitem__(
    m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, list(m.position)), VECTOR_QOS)
said = False
try:
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
        if not said and sub.get_publisher_count() >= 1:
            print("matched", flush=True)
            said = True
except (KeyboardInterrupt, ExternalShutdownException):
    pass
except Exception:  # SIGINT between rclpy.ok() and spin_once: the context is gone (RCLError)
    if rclpy.ok():
        raise
with open(out, "w") as fh:
    json.dump({str(k): v for k, v in got.items()}, fh)
"""


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    box: list[str] = []
    reader = threading.Thread(target=lambda: box.append(proc.stdout.readline().strip()), daemon=True)
    reader.start()
    reader.join(timeout)
    if not box:
        proc.kill()
    return box[0] if box else ""


def test_live_view_delivers_f_hat_equal_to_a_plain_subscriber_and_the_diagnostics(tmp_path):
    """Plant and observer at 250 Hz for 20 s, ``view`` beside them, the official client subscribed
    to everything it advertises: >= 99.9 % of f_hat arrive, decoded by the advertised schema to
    exactly what a plain rclpy subscriber received for the same stamps; the diagnostics arrive;
    a second client that vanishes mid-stream is counted, and nobody crashes. (250 Hz: six
    processes share 2 cores here - plant, observer, view, a plain subscriber, the client and this
    test - and on a machine where plant and observer alone take 0.5 and 0.7 of a core at 1 kHz
    (2026-12-22, bench/max_rate.py) the observer fell behind, 8 006 of 20 000 samples estimated
    in time; bench/latency.py measures the view beside the observer at 1 kHz.)"""
    rate, seconds, ns = 250.0, 20.0, "/live"
    with ros_test(tmp_path) as rt:
        (tmp_path / "plain.py").write_text(PLAIN_SUBSCRIBER)
        plain_out = tmp_path / "plain.json"
        sub = subprocess.Popen([sys.executable, str(tmp_path / "plain.py"), f"{ns}/f_hat", str(plain_out)],
                               env=rt.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        _STARTED.append(sub)
        obs = rt.observer(GAINS, ns)
        view, port = start_view([], rt.env, tmp_path / "view.log")
        rt.procs.append(view)
        a = ViewClient(port, "--emit", f"^{ns}/f_hat$|^/diagnostics$", "--decode")
        a.wait_for(lambda: a.of("advertise", topic=f"{ns}/f_hat") and a.of("advertise", topic="/diagnostics"),
                   30, "the observer's channels")
        assert _readline(sub, 30) == "matched", "the plain subscriber did not match the observer"
        plant = rt.plant(ns, {"rate": rate, "duration": seconds, "wait_for_subscribers": 2, "wait_topics": "['y']",
                              "start_delay": 1.0})
        a.wait_for(lambda: len(a.of("msg", topic=f"{ns}/f_hat")) >= 3 * rate, 60, "samples")
        b = ViewClient(port, "--drop", "1", "--drop-after-ms", "1500")  # connects, then vanishes mid-stream
        b.wait_for(lambda: b.of("dropped"), 30, "the second client to drop")
        b.close()
        assert plant.wait(60) == 0, plant.output()
        time.sleep(1.5)
        sub.send_signal(signal.SIGINT)
        assert sub.wait(30) == 0, sub.stdout.read()
        plain = {int(k): tuple(v) for k, v in json.loads(plain_out.read_text()).items()}
        counts = a.close()
        assert obs.running(), obs.output()
        assert view.running(), view.output()
        assert view.stop() == 0, view.output()

    diags = [st for e in a.of("msg", topic="/diagnostics") for st in e["msg"]["status"]
             if st["name"] == f"apo_ros observer: {ns}"]
    assert diags and diags[-1]["hardware_id"] == "circuit"
    last = {kv["key"]: kv["value"] for kv in diags[-1]["values"]}
    n = int(last["samples"])  # the f_hat the observer published (one per sample it estimated)
    assert n >= 0.95 * rate * seconds, f"the observer estimated {n} of {rate * seconds:.0f} samples: {last}"
    got = {int(e["msg"]["header"]["stamp"]["sec"]) * 1_000_000_000 + int(e["msg"]["header"]["stamp"]["nanosec"]):
           tuple(e["msg"]["position"]) for e in a.of("msg", topic=f"{ns}/f_hat")}
    assert len(plain) >= 0.999 * n, f"the plain subscriber itself got {len(plain)} of {n}"
    assert len(got) >= 0.999 * n, f"the Foxglove client got {len(got)} of {n} f_hat"
    common = got.keys() & plain.keys()
    assert len(common) >= 0.999 * n
    assert all(got[k] == plain[k] for k in common), "decoded values differ from rclpy's"
    assert counts and counts[0]["decode_errors"] == 0 and counts[0]["trailing"] == 0, counts
    assert set(counts[0]["topics"]) >= {f"{ns}/{t}" for t in ("u", "y", "theta", "x", "f", "x_hat", "residual", "f_hat",
                                                               "fault_state")} | {"/diagnostics"}
    out = view.output()
    assert "Traceback" not in out
    assert re.search(r"clients: 2 seen, at most 2 at once, 2 left", out), out[-2000:]


# ----------------------------------------------------------------------------------------------
# bags


@pytest.mark.parametrize("inherited", ["ignored", "blocked"])
def test_sigint_stops_the_bag_view_even_if_it_was_started_with_sigint_ignored_or_blocked(tmp_path, inherited):
    """A non-interactive shell starts ``apo_ros view BAG &`` with SIGINT ignored (and a parent
    thread can hand on a mask that blocks it): the view must still stop cleanly on SIGINT (it ran
    on until SIGKILL in two CI runs launched that way)."""
    def prepare():
        if inherited == "ignored":
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        else:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

    log = tmp_path / "view.log"
    with open(log, "w") as out:
        p = subprocess.Popen([sys.executable, "-m", "apo_ros", "view", str(BAG), "--port", "0"],
                             env=ros_env(None, str(tmp_path / "roslog")), stdout=out, stderr=subprocess.STDOUT,
                             preexec_fn=prepare)
    try:
        end = time.monotonic() + 30
        while not PORT_LINE.search(log.read_text()):
            assert p.poll() is None and time.monotonic() < end, log.read_text()
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        code = p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert code == 0 and "Traceback" not in log.read_text(), log.read_text()


def test_bag_view_plays_every_message_once_in_log_order_and_seeks_and_pauses(tmp_path, reference):
    require_network_rule()
    view, port = start_view([str(BAG)], ros_env(None, str(tmp_path / "roslog")), tmp_path / "view.log")
    try:
        c = ViewClient(port, "--emit", ".*")
        info = c.wait_for(lambda: c.of("serverInfo"), 30, "the server")[0]
        assert {"playbackControl", "time"} <= set(info["capabilities"])
        start = int(info["dataStartTime"]["sec"]) * 1_000_000_000 + int(info["dataStartTime"]["nsec"])
        topics = {t for t, _, _ in reference}
        c.wait_for(lambda: {e["topic"] for e in c.of("advertise")} >= topics, 30, "every topic advertised")
        assert c.quiet(0.5) and not c.of("msg"), "messages before play"

        # play it all at 10x: every message once, in log order
        c.send(op="play", speed=10.0)
        c.wait_for(lambda: c.of("state", status="ended"), 60, "the end of the bag")
        c.quiet(0.5)
        played = msgs(c)
        assert len(played) == len(reference)
        assert Counter(played) == Counter(reference)
        assert all(a[1] <= b[1] for a, b in zip(played, played[1:])), "not in log-time order"

        # seek to t = 20 s while paused: nothing comes until play; then the message at 20 s first
        t20 = start + 20_000_000_000
        c.send(op="pause", seek=str(t20))  # ns as a string: JSON numbers are doubles
        st = c.wait_for(lambda: [s for s in c.of("state") if s["did_seek"]], 10, "the seek")[0]
        assert st["status"] == "paused" and int(st["current_time"]) == t20
        time.sleep(1.0)
        assert len(msgs(c)) == len(played), "messages while paused"
        c.send(op="play", speed=1.0)
        c.wait_for(lambda: len(msgs(c)) > len(played) + 500, 20, "playback after the seek")
        c.send(op="pause")
        c.wait_for(lambda: c.of("state", status="paused", did_seek=False), 10, "the pause")
        c.quiet(0.5)
        after_seek = msgs(c)[len(played):]
        first = next(i for i, m in enumerate(reference) if m[1] >= t20)
        assert after_seek[0] == reference[first], "the first message after the seek is not the one at 20 s"
        assert after_seek == reference[first:first + len(after_seek)], "gaps or repeats after the seek"
        n_paused = len(msgs(c))
        time.sleep(1.0)
        assert len(msgs(c)) == n_paused, "messages while paused"
        # resume: playback goes on from where it paused
        c.send(op="play")
        c.wait_for(lambda: len(msgs(c)) > n_paused + 50, 20, "playback after the pause")
        resumed = msgs(c)[len(played):]
        assert resumed == reference[first:first + len(resumed)]
        c.close()
        assert view.running(), view.output()
    finally:
        code = view.stop()
    assert code == 0 and "Traceback" not in view.output(), view.output()


def test_ten_clients_at_once_half_vanishing_mid_stream(tmp_path, reference):
    """Ten connections at once, five cut without a close mid-stream: counted; the other five
    get every message of the topics they asked for, and the view goes on."""
    require_network_rule()
    view, port = start_view([str(BAG)], ros_env(None, str(tmp_path / "roslog")), tmp_path / "view.log")
    try:
        wanted = ("/circuit/f_hat", "/diagnostics")
        c = ViewClient(port, "--connections", "10", "--drop", "5", "--drop-after-ms", "700",
                       "--subscribe", "^(/circuit/f_hat|/diagnostics)$", "--emit", ".*")
        c.wait_for(lambda: len({e["conn"] for e in c.of("advertise", topic="/diagnostics")}) == 10, 30,
                   "ten connections")
        time.sleep(0.5)  # every connection's subscriptions reach the server
        c.send(op="play", speed=10.0)
        c.wait_for(lambda: len(c.of("dropped")) == 5, 30, "five connections to vanish")
        c.wait_for(lambda: c.of("state", status="ended"), 60, "the end of the bag")
        c.quiet(0.5)
        expected = Counter(m for m in reference if m[0] in wanted)
        for conn in range(5):
            assert Counter(msgs(c, conn)) == expected, f"connection {conn} missed messages"
        for conn in range(5, 10):
            assert 0 < len(msgs(c, conn)) < len(expected.keys())
        c.close()
        assert view.running(), view.output()
    finally:
        code = view.stop()
    out = view.output()
    assert code == 0 and "Traceback" not in out, out
    assert re.search(r"clients: 10 seen, at most 10 at once, 10 left", out), out[-2000:]


def test_damaged_bags_a_clear_error_or_what_is_intact(tmp_path):
    require_network_rule()
    env = ros_env(None, str(tmp_path / "roslog"))
    # metadata that is not a bag's: exit 2 naming the file, at once
    broken = tmp_path / "broken"
    shutil.copytree(BAG, broken)
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")
    p = NodeProcess("apo_ros", [], env, 60, tmp_path / "broken.log", args=["view", str(broken), "--port", "0"])
    assert p.wait(60) == 2, p.output()
    assert "metadata.yaml" in p.output() and "Traceback" not in p.output(), p.output()
    # a file cut in the middle: served up to the damage, and said so
    cut = tmp_path / "cut"
    shutil.copytree(BAG, cut)
    mcap = next(cut.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    intact = sum(1 for _ in BagReader(cut).messages())
    assert 0 < intact < BagReader(BAG).message_count
    view, port = start_view([str(cut)], env, tmp_path / "cut.log")
    try:
        c = ViewClient(port, "--emit", ".*")
        c.wait_for(lambda: len(c.of("advertise")) == len(BagReader(BAG).topics), 30, "the channels")
        c.send(op="play", speed=50.0)
        c.wait_for(lambda: c.of("state", status="ended"), 60, "the end of what is intact")
        c.quiet(0.5)
        assert len(msgs(c)) == intact
        c.close()
    finally:
        code = view.stop()
    assert code == 0 and "cut short" in view.output() and "Traceback" not in view.output(), view.output()


@pytest.mark.parametrize("mode", ["live", "bag"])
def test_a_port_in_use_or_a_host_off_loopback_is_a_clear_error(tmp_path, mode):
    require_network_rule()
    env = ros_env(None, str(tmp_path / "roslog"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        bag = [str(BAG)] if mode == "bag" else []
        p = NodeProcess("apo_ros", [], env, 60, tmp_path / "port.log", args=["view", *bag, "--port", str(port)])
        assert p.wait(60) == 2, p.output()
    assert f"--port: 127.0.0.1:{port} is in use" in p.output() and "Traceback" not in p.output(), p.output()
    p = NodeProcess("apo_ros", [], env, 60, tmp_path / "host.log", args=["view", *bag, "--host", "0.0.0.0"])
    assert p.wait(60) == 2 and "--host: '0.0.0.0' is not a loopback address" in p.output(), p.output()


# ----------------------------------------------------------------------------------------------
# the layout


def _schema_fields(type_name: str) -> dict[str, dict[str, tuple[str, bool]]]:
    """{message type: {field: (type, is_array)}} from the ros2msg text (an independent parse)."""
    blocks = message_definition(type_name).split("=" * 80 + "\n")
    out = {}
    for k, block in enumerate(blocks):
        lines = block.splitlines()
        name = type_name if k == 0 else lines[0].removeprefix("MSG: ").strip()
        pkg = name.split("/")[0]
        fields = {}
        for line in lines[(0 if k == 0 else 1):]:
            line = line.split("#")[0].strip()
            if not line or "=" in line.split()[-1] or len(line.split()) < 2:
                continue
            ftype, fname = line.split()[:2]
            arr = ftype.endswith("]")
            base = ftype.split("[")[0]
            if "/" not in base and base not in ("bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                                                "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"):
                base = f"{pkg}/{base}"
            fields[fname] = (base, arr)
        out[name] = fields
        short = name.replace("/msg/", "/")
        out[short] = fields
    return out


MATH_MODIFIERS = {"negative", "abs"}


def _layout_paths(doc) -> list[tuple[str, str]]:
    """(panel key, path) of every message path and topic in a layout document (either format)."""
    found = []

    def walk(node, key=""):
        if isinstance(node, dict):
            for k, v in node.items():
                if k in ("value", "topicToRender") and isinstance(v, str) and v.startswith("/"):
                    found.append((key or k, v))
                else:
                    walk(v, k)
        elif isinstance(node, list):
            for v in node:
                walk(v, key)

    walk(doc)
    return found


def _resolve(path: str, types: dict) -> tuple[str, list]:
    """(topic, steps) of a message path after checking every field against the schemas."""
    topic, _, rest = path.partition(".")
    if not rest:  # a panel's topic (the Diagnostics panels): a DiagnosticArray topic the observer publishes
        assert topic == "/diagnostics", path
        return topic, []
    steps = re.findall(r"([A-Za-z_][A-Za-z0-9_]*|@[a-z0-9]+)(?:\[(\d+)\])?", rest)
    assert steps and "".join(f".{n}" + (f"[{i}]" if i else "") for n, i in steps) == "." + rest, path
    type_name = "diagnostic_msgs/msg/DiagnosticArray" if topic == "/diagnostics" else "sensor_msgs/msg/JointState"
    current, out = type_name, []
    for name, index in steps:
        if name.startswith("@"):
            assert name[1:] in MATH_MODIFIERS and (name, index) == steps[-1], path
            out.append((name, None))
            continue
        fields = types[current]
        assert name in fields, f"{path}: {current} has no field {name!r}"
        current, arr = fields[name]
        assert bool(index) == arr, f"{path}: {name} is {'an' if arr else 'not an'} array"
        out.append((name, int(index) if index else None))
    assert current in ("float64", "uint8", "int8"), f"{path}: not a number ({current})"
    return topic, out


def test_the_shipped_layout_is_generated_and_names_only_topics_and_fields_that_exist(tmp_path):
    from apo_ros.io.gains import load_gains
    from apo_ros.jobs.offline import run_offline
    from apo_ros.view.layout import OUT_DIR, SHIPPED_NAMESPACES, layout_files
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    files = layout_files(GAINS)
    for name, text in files.items():
        assert (OUT_DIR / name).read_text() == text, f"regenerate: python -m apo_ros.view.layout --write ({name})"
    classic, sdk = (json.loads(files[n]) for n in ("apo_ros.json", "apo_ros.sdk.json"))
    assert set(classic) >= {"configById", "layout"} and sdk["version"] == 1
    panels = {pid.split("!")[0] for pid in classic["configById"]}
    assert {"Plot", "StateTransitions", "DiagnosticSummary", "DiagnosticStatusPanel", "Tab"} <= panels
    # every panel id the mosaics name has a config, and every config is placed
    placed = set()

    def ids(node):
        if isinstance(node, str):
            placed.add(node)
        elif isinstance(node, dict):
            ids(node["first"])
            ids(node["second"])
    ids(classic["layout"])
    for cfg in classic["configById"].values():
        for tab in cfg.get("tabs", []):
            ids(tab["layout"])
    assert placed == set(classic["configById"])

    gf = load_gains(GAINS)
    sizes = {"f": len(gf.gains.labels["faults"]), "f_hat": len(gf.gains.labels["faults"]),
             "fault_state": len(gf.gains.labels["faults"]), "x": len(gf.gains.labels["states"]),
             "x_hat": len(gf.gains.labels["states"]), "residual": gf.gains.m}
    types = _schema_fields("sensor_msgs/msg/JointState") | _schema_fields("diagnostic_msgs/msg/DiagnosticArray")
    paths = {p for doc in (classic, sdk) for _, p in _layout_paths(doc)}
    assert paths == {p for _, p in _layout_paths(classic)} == {p for _, p in _layout_paths(sdk)}
    resolved = {}
    for path in paths:
        topic, steps = _resolve(path, types)
        if topic != "/diagnostics":
            ns, _, base = topic.rpartition("/")
            assert ns in SHIPPED_NAMESPACES and base in sizes, path
            assert steps[0][0] in ("position", "velocity", "effort") and steps[0][1] < sizes[base], path
            assert base == "fault_state" or steps[0][0] == "position", path
        resolved[path] = (topic, steps)
    for j in range(sizes["f"]):  # per fault channel: f̂ against f, the band and the flag
        for ns in SHIPPED_NAMESPACES:
            assert {f"{ns}/f_hat.position[{j}]", f"{ns}/f.position[{j}]", f"{ns}/fault_state.velocity[{j}]",
                    f"{ns}/fault_state.velocity[{j}].@negative", f"{ns}/fault_state.effort[{j}]"} <= paths

    # the /circuit paths evaluate to numbers on a real bag: the reference recording run offline
    # (its f, x, ... plus the observer's x_hat, residual, f_hat and fault_state)
    out = tmp_path / "offline"
    run_offline(BAG, out, GAINS, "/circuit", False, "none", None)
    last = {}
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(out) as r:
        for conn, _, raw in r.messages():
            last[conn.topic] = store.deserialize_cdr(raw, conn.msgtype)
    for path, (topic, steps) in resolved.items():
        if steps and (topic == "/diagnostics" or topic.startswith("/circuit/")):
            value = last[topic]
            for name, index in steps:
                if name.startswith("@"):
                    value = -value
                    continue
                value = getattr(value, name)
                value = value[index] if index is not None else value
            assert math.isfinite(float(value)), path
    detail = [c for pid, c in classic["configById"].items() if pid.startswith("DiagnosticStatusPanel")]
    statuses = {(s.hardware_id, s.name) for s in last["/diagnostics"].status}
    assert ("circuit", "apo_ros observer: /circuit") in statuses
    assert {(c["selectedHardwareId"], c["selectedName"]) for c in detail} == \
        {("circuit", f"apo_ros observer: {ns}") for ns in SHIPPED_NAMESPACES}
