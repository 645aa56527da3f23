"""Benchmark - MCAP readers (issue 24): why the bag layer keeps a reader of its own. Every
message of the 10-minute 1 kHz bag of bench/long_bags.py (3 000 000 messages, zstd chunks,
indexed) read raw (no decoding), each reader in a process of its own (wall time from start,
peak RSS from wait4, the reader's own seconds), side by side in one run:

- apo_ros.io.chunks (numpy columns a chunk at a time, log-time order);
- the ``mcap`` package (pure Python, the official reader): the seeking reader in log-time
  order and in file order, and its stream reader (records in file order);
- rosbags' rosbag2 reader;
- roboto-mcap-codec (Rust, reads one channel of an indexed file at a time into Arrow; run
  with projection ``include=[]`` - no field decoded - once per channel) when it is importable
  (``pip install roboto-mcap-codec``: not a dependency; without it the row says so);

and the same crashed 10-minute recording (no summary, no footer, arrivals jittered by up to
3 ms: ``tools/make_long_bag.write_jittered_recording``), which only a reader that indexes it
first can give in log-time order: apo_ros against the stream reader's file order (the seeking
readers and rosbags need a summary).

    .venv/bin/python bench/readers.py [--dir /tmp/apo_long]
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from common import ROOT, save
from long_bags import ensure_bag, measured, settle

PY = sys.executable

READERS = {
    "apo_ros.io.chunks, log-time order": """
from apo_ros.io.chunks import ChunkReader
n = sum(len(b) for b in ChunkReader([path]).blocks())
""",
    "mcap 1.6 seeking reader, log-time order": """
from mcap.reader import make_reader
with open(path, "rb") as fh:
    n = sum(1 for _ in make_reader(fh).iter_messages(log_time_order=True))
""",
    "mcap 1.6 seeking reader, file order": """
from mcap.reader import make_reader
with open(path, "rb") as fh:
    n = sum(1 for _ in make_reader(fh).iter_messages(log_time_order=False))
""",
    "mcap 1.6 stream reader, file order": """
from mcap.exceptions import EndOfFile
from mcap.records import Message
from mcap.stream_reader import StreamReader
n = 0
try:
    for r in StreamReader(open(path, "rb")).records:
        n += isinstance(r, Message)
except EndOfFile:  # a crashed recording: no footer
    pass
""",
    "rosbags 0.11 rosbag2 reader": """
from rosbags.rosbag2 import Reader
with Reader(folder) as r:
    n = sum(1 for _ in r.messages())
""",
    "roboto-mcap-codec 0.3 (Rust), channel by channel": """
import mcap_codec as mc
from mcap.reader import make_reader
size = os.path.getsize(path)
fh = open(path, "rb")
def read_bytes(offset, length):
    fh.seek(offset)
    return fh.read(length)
with open(path, "rb") as f:
    ids = sorted(make_reader(f).get_summary().channels)
n = 0
for cid in ids:
    cur = mc.open_mcap_file(read_bytes, size, timestamp=mc.TimestampSource("message_log_time"),
                            projection=mc.Projection(include=[]), channel=mc.ChannelId(cid))
    n += sum(b.num_rows for b in cur)
""",
}

HARNESS = """
import os, sys, time
sys.path.insert(0, {root!r})
folder = sys.argv[1]
path = next(p for p in sorted(os.listdir(folder)) if p.endswith(".mcap"))
path = os.path.join(folder, path)
t = time.perf_counter()
{body}
t = time.perf_counter() - t
hwm = [line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM:")][0]
print(n, t, int(hwm) / 1024)
"""


def read_with(name: str, folder: Path) -> dict:
    settle()
    r = measured([PY, "-c", HARNESS.format(root=str(ROOT), body=READERS[name]), str(folder)], timeout=3600)
    if r["rc"] != 0:
        last = (r["err"].strip().splitlines() or ["?"])[-1]
        return dict(ok=False, error=last[:160])
    n, own, hwm = r["out"].split()
    # the peak RSS the process itself reached (VmHWM: wait4's figure counts the bench's own memory, copied at fork)
    return dict(ok=True, messages=int(n), seconds=float(own), process_seconds=r["seconds"], rss_mb=float(hwm))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", default="/tmp/apo_long", help="where the long bags are (generated if missing)")
    a = ap.parse_args()
    d = Path(a.dir)
    d.mkdir(parents=True, exist_ok=True)
    ensure_bag(d / "l10", 10)
    crashed = d / "crashed10"
    if not (crashed / "metadata.yaml").exists():
        sys.path.insert(0, str(ROOT / "tools"))
        from make_long_bag import write_jittered_recording

        import shutil

        shutil.rmtree(crashed, ignore_errors=True)
        write_jittered_recording(d / "l10", crashed, 3_000_000)
    try:
        import mcap_codec  # noqa: F401
        rust = True
    except ImportError:
        rust = False
    res: dict = {"load_before": os.getloadavg()[0], "indexed": {}, "crashed": {}}
    rows = []
    ours = None
    for name in READERS:
        if "roboto" in name and not rust:
            res["indexed"][name] = dict(ok=False, error="not installed (pip install roboto-mcap-codec)")
        else:
            res["indexed"][name] = read_with(name, d / "l10")
        r = res["indexed"][name]
        if ours is None:
            ours = r
        if r["ok"]:
            rows.append(f"| {name} | indexed 10 min | {r['seconds']:.1f} s | {r['messages'] / r['seconds']:,.0f} msg/s | "
                        f"{r['rss_mb']:.0f} MB | {r['seconds'] / ours['seconds']:.1f}x |")
        else:
            rows.append(f"| {name} | indexed 10 min | - | {r['error']} | | |")
    for name in ("apo_ros.io.chunks, log-time order", "mcap 1.6 stream reader, file order",
                 "mcap 1.6 seeking reader, log-time order", "rosbags 0.11 rosbag2 reader"):
        r = res["crashed"][name] = read_with(name, crashed)
        base = res["crashed"]["apo_ros.io.chunks, log-time order"]
        if r["ok"]:
            rows.append(f"| {name} | crashed 10 min (no index) | {r['seconds']:.1f} s | "
                        f"{r['messages'] / r['seconds']:,.0f} msg/s | {r['rss_mb']:.0f} MB | "
                        f"{r['seconds'] / base['seconds']:.1f}x |")
        else:
            rows.append(f"| {name} | crashed 10 min (no index) | - | fails: {r['error']} | | |")
    res["load_after"] = os.getloadavg()[0]
    table = "\n".join([
        "Raw read (no decoding) of every message, each reader a process of its own (its own seconds; its own "
        "peak RSS, VmHWM), side by side in one run: the 10-minute 1 kHz bag (3,000,000 messages, zstd chunks, indexed) "
        "and the same recording crashed (no summary, no footer, arrivals jittered by up to 3 ms)",
        "",
        "| reader | bag | time | rate | peak RSS | against apo_ros |",
        "| --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"Load average {res['load_before']:.1f} before, {res['load_after']:.1f} after (2 cores).",
    ])
    save("readers", res, table)


if __name__ == "__main__":
    main()
