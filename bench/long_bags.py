"""Benchmark - bags of any length (issue 13): offline, report, recover and play on 10- and
60-minute recordings at 1 kHz (u, y, θ, x, f; from tools/make_long_bag.py, generated if
missing, not committed), every command a separate process measured by wait4 (wall time, peak
RSS), side by side in one run:

- the I/O floor: every message of the bag read raw (no decoding) with the fastest reader here
  (apo_ros.io.chunks; rosbags' raw read of the 10-minute bag alongside), and ``offline``'s ratio
  to it (target <= 2.0), like for like: both as processes (wall time, start-up included), and
  both in-process (the seconds each reports, start-up excluded); ``--rounds`` times each,
  alternating, medians reported with every round's ratio (this shared machine drifts);
- ``offline`` on both bags: samples/s end to end (target >= 100 000 on the 60-minute one) and
  peak RSS (target <= 400 MB, the 10-minute one within 10 % of it: memory flat in length);
  its reading process's peak (VmHWM, which offline prints) is added to wait4's, so the figure
  is an upper bound of the two processes together;
- ``report`` on the 60-minute output (targets <= 60 s, <= 400 MB) and its metrics on the
  10-minute output against an in-memory computation (every sample held in arrays) to 1e-12;
- a 10-minute recording whose writer was SIGKILLed (the recorder's crash-safe writer; the
  messages arriving up to 3 ms after their log time, ``write_jittered_recording``): read raw
  as left (no summary, no footer: indexed by a scan first) against the indexed bag's raw read
  (peak RSS, target <= 1.5x), ``offline`` on it (its f_hat against the indexed bag's), then
  ``recover`` of it; and ``play`` of the 60-minute bag: seconds from start to the first message received
  (median of 3: DDS discovery varies; a round of about 3.6 s comes now and then, 1 in 5 on
  2026-12-23 with this code and with the code of the day before alike: discovery, not reading).

    tools/netns.sh --private .venv/bin/python bench/long_bags.py [--dir /tmp/apo_long]
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

from common import ROOT, require_private_network, save

PY = sys.executable
GAINS = ROOT / "config" / "circuit_apo.yaml"


def run(args: list[str], timeout: float = 1800, env: dict | None = None) -> dict:
    """A command as a process: wall seconds, exit code, output."""
    t0 = time.perf_counter()
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
    return dict(seconds=time.perf_counter() - t0, rc=p.returncode, out=out, err=err)


def measured(args: list[str], timeout: float = 1800) -> dict:
    """``run`` with the peak RSS [MB] of exactly this process, from wait4."""
    import threading

    t0 = time.perf_counter()
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    out_chunks, err_chunks = [], []

    def pump(stream, into):
        for line in iter(stream.readline, b""):
            into.append(line)
    threads = [threading.Thread(target=pump, args=(p.stdout, out_chunks), daemon=True),
               threading.Thread(target=pump, args=(p.stderr, err_chunks), daemon=True)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + timeout
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            p.kill()
        time.sleep(0.01)
    seconds = time.perf_counter() - t0
    for t in threads:
        t.join(5)
    p.returncode = os.waitstatus_to_exitcode(status)
    return dict(seconds=seconds, rss_mb=ru.ru_maxrss / 1024, rc=p.returncode,
                out=b"".join(out_chunks).decode(errors="replace"), err=b"".join(err_chunks).decode(errors="replace"))


RAW_READ = """
import sys, time
sys.path.insert(0, {root!r})
from apo_ros.io.bag import BagReader
t = time.perf_counter(); n = 0
for block, _ in BagReader(sys.argv[1]).blocks():
    n += len(block)
t = time.perf_counter() - t
hwm = [line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM:")][0]
print(n, t, int(hwm) / 1024)  # messages, seconds, this process's own peak RSS [MB]
"""

ROSBAGS_READ = """
import sys, time
from rosbags.rosbag2 import Reader
t = time.perf_counter(); n = 0
with Reader(sys.argv[1]) as r:
    for _ in r.messages():
        n += 1
print(n, time.perf_counter() - t)
"""

KILLED_RECORDING = """
import os, signal, sys
sys.path.insert(0, {root!r})
sys.path.insert(0, {tools!r})
from make_long_bag import write_jittered_recording
# the recorder's writer (crash-safe, one message at a time), arrivals up to 3 ms after log time
n = write_jittered_recording(sys.argv[1], sys.argv[2], 3_000_000)
print(n, flush=True)
os.kill(os.getpid(), signal.SIGKILL)  # before close: what a crash leaves
"""


def ensure_bag(folder: Path, minutes: float) -> None:
    if (folder / "metadata.yaml").exists():
        return
    shutil.rmtree(folder, ignore_errors=True)
    r = run([PY, str(ROOT / "tools" / "make_long_bag.py"), "--minutes", str(minutes), "-o", str(folder)], 7200)
    if r["rc"] != 0:
        sys.exit(f"generating {folder} failed:\n{r['err']}")


def settle() -> None:
    """Before a measured command: the previous one's output (gigabytes, just removed) is off
    the disk's hands, so that neither the raw read nor ``offline`` pays for the other's I/O."""
    os.sync()
    time.sleep(1.0)


def samples_of(out: str) -> int:
    m = re.search(r"^(\d+) samples from", out, re.M)
    return int(m.group(1)) if m else 0


def reader_mb(out: str) -> float:
    """The peak memory of offline's reading process [MB] (0 if it read in a thread): the
    bench's peak RSS of offline is its own plus this one's (an upper bound of the two together)."""
    m = re.search(r"^read in a process of its own \(peak memory ([0-9.]+) MB", out, re.M)
    return float(m.group(1)) if m else 0.0


def own_seconds(out: str) -> float:
    """The seconds ``offline`` says it took (open the bag to the new bag in place: no start-up)."""
    m = re.search(r"^\d+ samples from \d+ messages in ([0-9.]+) s", out, re.M)
    return float(m.group(1)) if m else float("nan")


def first_message_seconds(bag: Path, topic: str) -> tuple[float, float]:
    """(seconds from starting ``apo_ros play BAG`` to the first message received here, seconds
    to open the bag and read its first message in-process)."""
    from apo_ros.io.bag import BagReader

    t = time.perf_counter()
    next(iter(BagReader(bag).messages([topic])))
    open_s = time.perf_counter() - t
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from apo_ros.ros.launch import require_private_network

    require_private_network()
    rclpy.init()
    node = rclpy.create_node("bench_play_probe")
    got = []
    node.create_subscription(JointState, topic, lambda m: got.append(time.perf_counter()),
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    t0 = time.perf_counter()
    p = subprocess.Popen([PY, "-m", "apo_ros", "play", str(bag)], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        end = time.monotonic() + 60
        while not got and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            subprocess.run(["fastdds", "shm", "clean"], capture_output=True, timeout=30)
        node.destroy_node()
        rclpy.shutdown()
    return (got[0] - t0 if got else float("nan")), open_s


def f_hat_difference(a: Path, b: Path) -> float:
    """Largest absolute difference between two offline outputs' f_hat, stamp by stamp (the same
    stamps required)."""
    import numpy as np

    from apo_ros.io.bag import BagReader
    from apo_ros.io.cdr import decode_joint_states

    def f_hat(folder: Path) -> tuple[np.ndarray, np.ndarray]:
        st, vals = [], []
        for block, _ in BagReader(folder).blocks(["/circuit/f_hat"]):
            s, v, _, same = decode_joint_states(block.rows_equal_size(np.arange(len(block))))
            assert same.all()
            st.append(s)
            vals.append(v)
        s, v = np.concatenate(st), np.concatenate(vals)
        o = np.argsort(s, kind="stable")
        return s[o], v[o]

    (sa, va), (sb, vb) = f_hat(a), f_hat(b)
    assert np.array_equal(sa, sb), "not the same samples"
    return float(np.abs(va - vb).max())


def in_memory_check(out10: Path) -> float:
    """Largest relative difference between report's streaming metrics and compute_metrics over
    every sample of the 10-minute output held in memory (decoded message by message)."""
    import numpy as np

    from apo_ros.io.bag import BagReader
    from apo_ros.io.cdr import decode_joint_states
    from apo_ros.jobs.report import make_report
    from apo_ros.sim.metrics import compute_metrics, fault_windows_from_truth
    from apo_ros.sim.simulation import channel_names

    series: dict[str, dict[int, np.ndarray]] = {}
    names = ("f_hat", "residual", "f", "x", "x_hat", "fault_state")
    reader = BagReader(out10)
    for block, topic_of in reader.blocks([f"/circuit/{k}" for k in names]):
        for c in np.unique(block.channel).tolist():
            rows = np.flatnonzero(block.channel == c)
            k = topic_of[c].rsplit("/", 1)[1]
            st, pos, _, eff, labels, same = decode_joint_states(block.rows_equal_size(rows), ("position", "velocity",
                                                                                              "effort"))
            assert same.all()
            vals = eff if k == "fault_state" else pos
            d = series.setdefault(k, {})
            d.update(zip(st.tolist(), vals))
            if k == "f_hat":
                lab = labels
    keys = sorted(set(series["f_hat"]) & set(series["residual"]) & set(series["f"]))
    get = lambda k: np.array([series[k][s] for s in keys])  # noqa: E731
    t = (np.array(keys) - keys[0]) / 1e9
    f = get("f")
    want = compute_metrics(t, f, get("f_hat"), fault_windows_from_truth(t, f), get("fault_state") > 0.5, get("x"),
                           get("x_hat"), get("residual"), channel_names(lab))
    series.clear()
    got = make_report(out10, out10.parent / "report10").metrics["/circuit"]
    worst = 0.0
    for a, b in zip(want.faults, got.faults):
        for k in ("rmse", "f_rms", "max_err", "amplitude", "detection_delay", "recovery"):
            x, y = getattr(a, k), getattr(b, k)
            if x is None or y is None:
                assert x is y, k
                continue
            worst = max(worst, abs(x - y) / max(abs(x), 1e-300))
    for k in ("fault_free_rms", "fault_free_max", "state_rmse"):
        x, y = np.asarray(getattr(want, k)), np.asarray(getattr(got, k))
        worst = max(worst, float(np.max(np.abs(x - y) / np.maximum(np.abs(x), 1e-300))))
    assert len(want.faults) == len(got.faults) and (want.false_alarms == got.false_alarms).all()
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", default="/tmp/apo_long", help="where the long bags are (generated if missing)")
    ap.add_argument("--skip-60", action="store_true", help="only the 10-minute bag (quick look)")
    ap.add_argument("--rounds", type=int, default=5,
                    help="raw read and offline, alternating, this many times per bag (medians reported)")
    a = ap.parse_args()
    require_private_network()  # the play part starts DDS: refuse now, not after ten minutes of work
    d = Path(a.dir)
    d.mkdir(parents=True, exist_ok=True)
    lengths = [10] if a.skip_60 else [10, 60]
    for m in lengths:
        ensure_bag(d / f"l{m}", m)
    res: dict = {"load_before": os.getloadavg()[0]}
    rows = []
    for m in lengths:
        bag, out = d / f"l{m}", d / f"o{m}"
        rounds = []
        for _ in range(max(1, a.rounds)):  # alternating: the machine's drift hits both alike
            shutil.rmtree(out, ignore_errors=True)
            settle()
            raw = run([PY, "-c", RAW_READ.format(root=str(ROOT)), str(bag)])
            settle()
            n_msgs, raw_s, _ = raw["out"].split()
            off = measured([PY, "-m", "apo_ros", "offline", str(bag), "-o", str(out), "--gains", str(GAINS)])
            assert off["rc"] == 0, off["err"]
            rounds.append(dict(raw_process=raw["seconds"], raw_own=float(raw_s), offline_process=off["seconds"],
                               offline_own=own_seconds(off["out"]), rss_mb=off["rss_mb"] + reader_mb(off["out"]),
                               reader_rss_mb=reader_mb(off["out"]), samples=samples_of(off["out"])))
        med = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
        n = rounds[0]["samples"]
        ratio_p = statistics.median(r["offline_process"] / r["raw_process"] for r in rounds)
        ratio_o = statistics.median(r["offline_own"] / r["raw_own"] for r in rounds)
        rss = max(r["rss_mb"] for r in rounds)
        # like for like: both as processes (start-up and imports included), and both in-process
        res[f"offline_{m}"] = dict(samples=n, seconds=med["offline_process"], samples_per_s=n / med["offline_process"],
                                   rss_mb=rss, raw_read_seconds=med["raw_own"], messages=int(n_msgs),
                                   raw_read_process_seconds=med["raw_process"], in_process_seconds=med["offline_own"],
                                   ratio_to_raw_read=ratio_p, ratio_in_process=ratio_o, rounds=rounds)
        each = ", ".join(f"{r['offline_own'] / r['raw_own']:.2f}" for r in rounds)
        rows.append(f"| `offline`, {m} min ({n:,} samples, {int(n_msgs):,} messages) | {med['offline_process']:.1f} s | "
                    f"{n / med['offline_process']:,.0f} samples/s | {rss:.0f} MB | raw read {med['raw_process']:.1f} s "
                    f"as a process, ratio {ratio_p:.2f}; in-process {med['offline_own']:.2f} s against "
                    f"{med['raw_own']:.2f} s, ratio {ratio_o:.2f} (rounds: {each}) |")
        rep = measured([PY, "-m", "apo_ros", "report", str(out), "--out", str(d / f"report{m}")])
        assert rep["rc"] == 0, rep["err"]
        res[f"report_{m}"] = dict(seconds=rep["seconds"], rss_mb=rep["rss_mb"])
        rows.append(f"| `report`, {m} min | {rep['seconds']:.1f} s | | {rep['rss_mb']:.0f} MB | |")
    rb = run([PY, "-c", ROSBAGS_READ, str(d / "l10")])
    rb_n, rb_s = rb["out"].split()
    res["rosbags_raw_read_10"] = dict(seconds=float(rb_s), messages=int(rb_n))
    rows.append(f"| raw read of the 10 min bag with rosbags (for comparison) | {float(rb_s):.1f} s | "
                f"{int(rb_n) / float(rb_s):,.0f} messages/s | | |")
    # recover a SIGKILLed 10-minute recording
    killed = d / "killed10"
    shutil.rmtree(killed, ignore_errors=True)
    k = run([PY, "-c", KILLED_RECORDING.format(root=str(ROOT), tools=str(ROOT / "tools")), str(d / "l10"),
             str(killed)], 3600)
    written = int(k["out"].split()[0])
    # read as the crash left it (no summary, no footer, arrivals jittered): indexed first, in bounded memory
    settle()
    idx = measured([PY, "-c", RAW_READ.format(root=str(ROOT)), str(d / "l10")])
    settle()
    unx = measured([PY, "-c", RAW_READ.format(root=str(ROOT)), str(killed)])
    (n_u, s_u, m_u), (n_i, s_i, m_i) = (tuple(float(x) for x in r["out"].split()) for r in (unx, idx))
    ratio_mem = m_u / m_i  # each process's own peak (VmHWM; wait4's counts this process's memory copied at fork)
    res["raw_read_crashed_10"] = dict(seconds=s_u, rss_mb=m_u, messages=int(n_u), indexed_seconds=s_i,
                                      indexed_rss_mb=m_i, rss_ratio=ratio_mem)
    rows.append(f"| raw read of a SIGKILLed 10 min recording as left (no summary, no footer; arrivals jittered by up "
                f"to 3 ms) | {res['raw_read_crashed_10']['seconds']:.1f} s | "
                f"{int(n_u):,} messages in log-time order | {m_u:.0f} MB | the indexed bag: {s_i:.1f} s, "
                f"{m_i:.0f} MB (each process's own peak, VmHWM); memory {ratio_mem:.2f}x (target <= 1.5) |")
    shutil.rmtree(d / "okilled", ignore_errors=True)
    settle()
    ok = measured([PY, "-m", "apo_ros", "offline", str(killed), "-o", str(d / "okilled"), "--gains", str(GAINS)])
    assert ok["rc"] == 0, ok["err"]
    diff = f_hat_difference(d / "o10", d / "okilled")
    res["offline_crashed_10"] = dict(seconds=ok["seconds"], rss_mb=ok["rss_mb"] + reader_mb(ok["out"]),
                                     samples=samples_of(ok["out"]), f_hat_max_difference=diff)
    rows.append(f"| `offline` of that recording as left | {ok['seconds']:.1f} s | {samples_of(ok['out']):,} samples | "
                f"{res['offline_crashed_10']['rss_mb']:.0f} MB | f_hat against the indexed bag's: largest "
                f"difference {diff:.1e} |")
    rec = measured([PY, "-m", "apo_ros", "recover", str(killed)])
    assert rec["rc"] == 0, rec["err"]
    from apo_ros.io.bag import BagReader

    back = BagReader(killed).message_count
    res["recover_killed_10"] = dict(seconds=rec["seconds"], rss_mb=rec["rss_mb"], written=written, recovered=back)
    rows.append(f"| `recover` of a SIGKILLed 10 min recording ({written:,} messages written) | {rec['seconds']:.1f} s "
                f"| {back:,} recovered | {rec['rss_mb']:.0f} MB | |")
    for m in lengths:  # the same for both lengths: nothing in play's start grows with the bag
        tries = [first_message_seconds(d / f"l{m}", "/circuit/u") for _ in range(3)]  # discovery varies
        first = statistics.median(t[0] for t in tries)
        open_s = statistics.median(t[1] for t in tries)
        res[f"play_first_message_{m}"] = dict(seconds=first, open_seconds=open_s, tries=tries)
        rows.append(f"| `play` of the {m} min bag: process start to first message received here (median of 3: "
                    f"{', '.join(f'{t[0]:.2f}' for t in tries)}) | {first:.2f} s | of which opening the bag and "
                    f"reading its first message {open_s * 1e3:.0f} ms | | |")
    worst = in_memory_check(d / "o10")
    res["report_metrics_max_relative_difference_10"] = worst
    res["load_after"] = os.getloadavg()[0]
    last = f"offline_{lengths[-1]}"
    table = "\n".join([
        f"Bags of any length: 1 kHz circuit recordings of {' and '.join(f'{m}' for m in lengths)} minutes "
        "(u, y, theta, x, f; zstd), each command a process (wall time, peak RSS from wait4)",
        "",
        "| what | time | rate | peak RSS | |",
        "| --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"Targets: `offline` >= 100 000 samples/s on the longest bag ({res[last]['samples_per_s']:,.0f}), "
        f"<= 400 MB ({res[last]['rss_mb']:.0f} MB), ratio to the raw read <= 2.0 "
        f"({res[last]['ratio_to_raw_read']:.2f} as processes, {res[last]['ratio_in_process']:.2f} in-process); `report` <= 60 s and <= 400 MB on the longest output; "
        f"report's streaming metrics against every sample in memory (10 min): largest relative difference "
        f"{worst:.1e} (target 1e-12). Load average {res['load_before']:.1f} before, {res['load_after']:.1f} after "
        f"(2 cores).",
    ])
    save("long_bags", res, table)


if __name__ == "__main__":
    main()
