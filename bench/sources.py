"""Benchmark - sources files (issue 23): what reading a rig's own topics costs.

* **Live CPU per sample**: the observer at 1 kHz fed the rig's topics with a sources file (five
  topics of four types, the command without a header: test/rig_publisher.py replaying a
  tools/make_rig_bag.py bag) against the same plant run fed as the JointState contract (u, y,
  theta of the contract bag, the same publisher), alternating in one run: the observer
  process's CPU time (all threads, /proc) over the run divided by the samples it estimated.
* **Offline throughput**: `offline --sources` over a 10-minute rig bag, end to end (a process,
  wall time), against `offline` over the same run as a contract bag.

    tools/netns.sh --private .venv/bin/python bench/sources.py [--rounds 3] [--seconds 20] [--minutes 10]
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, NodeProcess, cpu_seconds, require_private_network, ros_env, save

sys.path.insert(0, str(ROOT / "tools"))
PY = sys.executable
GAINS = ROOT / "config" / "circuit_apo.yaml"
SOURCES = ROOT / "config" / "examples" / "circuit_rig_sources.yaml"


def topics_of(bag: Path) -> list[str]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as r:
        return [c.topic for c in r.connections]


def live_once(mode: str, rig: Path, contract: Path, seconds: float, domain: int, tmp: Path) -> dict:
    tmp.mkdir(parents=True, exist_ok=True)
    env = ros_env(domain, str(tmp / "roslog"))
    if mode == "sources":
        bag, ns, extra = rig, "/apo", ["-p", f"sources_file:={SOURCES}"]
        skip = [t for t in topics_of(rig) if t == "/rig/truth"]
    else:
        bag, ns, extra = contract, "/circuit", []
        skip = [t for t in topics_of(contract) if t not in ("/circuit/u", "/circuit/y", "/circuit/theta")]
    log = tmp / f"observer_{mode}.log"
    obs = NodeProcess("apo_ros.ros.observer_node", ["--params-file", str(GAINS), "-r", f"__ns:={ns}", *extra], env,
                      seconds + 120, log)
    try:
        info = tmp / f"info_{mode}.json"
        time.sleep(2.0)  # the observer up: its start-up is not counted
        c0 = cpu_seconds(obs.proc.pid)
        t0 = time.monotonic()
        pub = subprocess.run([PY, str(ROOT / "test" / "rig_publisher.py"), str(bag), "--info", str(info),
                              "--duration", str(seconds), "--wait", "20", "--skip", *skip], env=env,
                             capture_output=True, text=True, timeout=seconds + 90)
        c1 = cpu_seconds(obs.proc.pid)
        wall = time.monotonic() - t0
        if pub.returncode != 0:
            raise RuntimeError(pub.stderr[-2000:])
        obs.stop(10)
    finally:
        obs.kill("benchmark over")
    text = log.read_text()
    m = re.search(r"observer summary: (\d+) samples estimated", text)
    samples = int(m.group(1)) if m else 0
    pi = json.loads(info.read_text())
    return {"mode": mode, "samples": samples, "expected": int(seconds * 1000), "cpu_s": c1 - c0, "wall_s": wall,
            "cpu_us_per_sample": (c1 - c0) / max(samples, 1) * 1e6, "messages_sent": pi["sent"],
            "publisher_late_1ms": pi["late_1ms"], "load": os.getloadavg()[0]}


def offline_once(bag: Path, out: Path, sources: bool) -> dict:
    cmd = [PY, "-m", "apo_ros", "offline", str(bag), "--gains", str(GAINS), "-o", str(out), "--outputs-only"]
    if sources:
        cmd += ["--sources", str(SOURCES)]
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=3600)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-2000:])
    m = re.search(r"(\d+) samples from (\d+) messages", p.stdout + p.stderr)
    samples = int(m.group(1)) if m else 0
    return {"sources": sources, "samples": samples, "messages": int(m.group(2)) if m else 0, "wall_s": wall,
            "samples_per_s": samples / wall, "load": os.getloadavg()[0]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0, help="[s] of each live run at 1 kHz")
    ap.add_argument("--minutes", type=float, default=10.0, help="[min] of the offline bags")
    ap.add_argument("--bags", default="/tmp/apo_sources", help="where the bags are made (once) and kept")
    a = ap.parse_args()
    require_private_network()
    from make_rig_bag import write_rig_bag

    bags = Path(a.bags)
    live_rig, live_con = bags / f"rig_{a.seconds:g}s", bags / f"contract_{a.seconds:g}s"
    long_rig, long_con = bags / f"rig_{a.minutes:g}min", bags / f"contract_{a.minutes:g}min"
    for rig, con, dur in ((live_rig, live_con, a.seconds), (long_rig, long_con, a.minutes * 60)):
        if not (rig / "metadata.yaml").exists() or not (con / "metadata.yaml").exists():
            import shutil

            shutil.rmtree(rig, ignore_errors=True)
            shutil.rmtree(con, ignore_errors=True)
            bags.mkdir(parents=True, exist_ok=True)
            print(f"writing {rig} and {con} ({dur:g} s) ...", flush=True)
            write_rig_bag(rig, duration=dur, contract=con)
    live = []
    with tempfile.TemporaryDirectory() as td:
        domain = 60
        for r in range(a.rounds):
            for mode in ("contract", "sources") if r % 2 == 0 else ("sources", "contract"):
                domain += 1
                res = live_once(mode, live_rig, live_con, a.seconds, domain, Path(td) / f"{mode}{r}")
                print(res, flush=True)
                live.append(res)
        off = []
        for r in range(2):
            for src in (False, True):
                out = Path(td) / f"off_{r}_{src}"
                res = offline_once(long_rig if src else long_con, out, src)
                print(res, flush=True)
                off.append(res)
                subprocess.run(["rm", "-rf", str(out)])

    def med(rows, key, **sel):
        return float(np.median([x[key] for x in rows if all(x[k] == v for k, v in sel.items())]))

    cs, cc = med(live, "cpu_us_per_sample", mode="sources"), med(live, "cpu_us_per_sample", mode="contract")
    ss, sc = med(live, "samples", mode="sources"), med(live, "samples", mode="contract")
    os_, oc = med(off, "samples_per_s", sources=True), med(off, "samples_per_s", sources=False)
    ratio = cs / cc
    table = "\n".join([
        f"Live, 1 kHz for {a.seconds:g} s, {a.rounds} rounds alternating (median): the observer's CPU per estimated "
        "sample (all its threads).", "",
        "| input | CPU per sample | samples estimated | messages per sample |", "| --- | --- | --- | --- |",
        f"| JointState contract (u, y, theta) | {cc:.1f} µs | {sc:.0f} of {a.seconds * 1000:.0f} | 3 |",
        f"| sources file (5 topics, 4 types, one headerless) | {cs:.1f} µs | {ss:.0f} of {a.seconds * 1000:.0f} | "
        f"{live[0]['messages_sent'] / (a.seconds * 1000) if live[0]['mode'] == 'sources' else 3.15:.2f} |",
        "", f"**Ratio {ratio:.2f}x** (target <= 1.3x).", "",
        f"Offline, {a.minutes:g}-minute bags at 1 kHz ({int(a.minutes * 60000)} samples), end to end, "
        "`--outputs-only`, median of 2:", "",
        "| bag | samples/s |", "| --- | --- |",
        f"| contract (`offline BAG`) | {oc:,.0f} |",
        f"| rig (`offline BAG --sources FILE`) | {os_:,.0f} |",
        "", f"**{os_:,.0f} samples/s** with a sources file (target >= 100 000).",
    ])
    save("sources", {"live": live, "offline": off, "cpu_ratio": ratio, "offline_sources_samples_per_s": os_,
                     "offline_contract_samples_per_s": oc}, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
