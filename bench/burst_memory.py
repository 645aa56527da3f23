"""Benchmark - what bounds the observer's memory under a burst of large messages, and whether it
keeps estimating (issue 26): the plant at ``--rate`` (1 kHz), 300 messages of 8 MB on u
(bench/flood_node.py, its writer with Fast DDS's defaults) once 3000 samples are estimated. The
observer's memory settings vary, each a copy of config/fastdds_observer.xml with one change (or
the shipped node under another allocation policy), the variants alternating in one run;
``noburst`` is the shipped observer without the burst, the control that says what this machine's
CPU allows at that rate. Per run: the observer's RSS before, at its peak and 5 s after the last
8 MB message was sent; the longest wait between two f_hat arrivals at a listener here from the
burst's start to 5 s after its end; the share of the plant's samples (y at the listener) with an
f_hat once the observer caught up (its estimates stopped coming for 3 s after the plant's end),
and how many were still to come 5 s after the burst (late, not lost); the 8 MB messages the
observer's callback took (the middleware dropped or never completed the others); the observer's
CPU seconds over the burst.

    tools/netns.sh --private .venv/bin/python bench/burst_memory.py [--rounds 2] [--rate 1000]
        [--variants noburst shipped cap5000 max_samples100 max_samples1000 realloc]
    tools/netns.sh --private .venv/bin/python bench/burst_memory.py --variants shipped heap trim \
        --name burst_memory_alloc

Variants: ``shipped``: DYNAMIC reader memory (a sample's payload allocated for it and freed when
taken), resource limits that let qos.depth be what it says, glibc's mmap threshold fixed at
1 MiB (a freed payload goes back to the system at once). ``cap5000``: Fast DDS's default resource
limits (at most 5000 samples per reader whatever qos.depth says: the observer before issue 26).
``max_samplesN``: a reader-side limit, resourceLimitsQos max_samples = N. ``realloc``:
rmw_fastrtps's own PREALLOCATED_WITH_REALLOC (payload buffers grown and kept). ``heap``: the
shipped node with glibc's own growing mmap threshold (bench/trim_observer.py); ``trim``: ``heap``
and malloc_trim(0) every 0.5 s. PREALLOCATED is no variant: rmw_fastrtps bounds a JointState's
payload at 27 bytes (its type's max_serialized_size), and such a reader refuses every real one
("Change payload size of '116' bytes is larger than the history payload size of '27' bytes").
Each run checks that Fast DDS took the variant's file (no XMLPARSER error in the observer's log).
"""
import argparse
import json
import os
import re
import tempfile
import time
from pathlib import Path

from burst_depth import GAINS, World
from common import ROOT, cpu_seconds, require_private_network, rss_kib, save

SHIPPED = ROOT / "config" / "fastdds_observer.xml"


READER_LIMITS = re.compile(r"(<data_reader .*?<topic>\s*)<resourceLimitsQos>.*?</resourceLimitsQos>(\s*</topic>)", re.S)


def variant_xml(name: str) -> str | None:
    """The observer's profile file for a variant (None: the shipped file, as the node loads it)."""
    text = SHIPPED.read_text()
    assert READER_LIMITS.search(text), "the shipped file's reader resource limits"
    if name in ("shipped", "noburst", "heap", "trim"):
        return None
    if name == "realloc":
        return text.replace("<historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>", "")
    if name == "cap5000":  # Fast DDS's default resource limits: at most 5000 samples, whatever the depth
        return READER_LIMITS.sub(r"\1\2", text)
    m = re.fullmatch(r"max_samples(\d+)", name)
    if m:
        n = int(m.group(1))
        limits = (f"<resourceLimitsQos><max_samples>{n}</max_samples><max_instances>1</max_instances>"
                  f"<max_samples_per_instance>{n}</max_samples_per_instance>"
                  f"<allocated_samples>{min(n, 100)}</allocated_samples></resourceLimitsQos>")
        return READER_LIMITS.sub(lambda mm: mm.group(1) + limits + mm.group(2), text)
    raise SystemExit(f"unknown variant {name}")


def burst(variant: str, domain: int, tmp: Path, rate: float, duration: float = 25.0) -> dict:
    w = World(domain, tmp, "/burst", 0.1, 16384)
    try:
        env = w.env
        xml = variant_xml(variant)
        if xml is not None:
            path = tmp / "fastdds_observer.xml"
            path.write_text(xml)
            env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(path), RMW_FASTRTPS_USE_QOS_FROM_XML="1")
        if variant in ("heap", "trim"):  # the shipped profile, glibc's allocation policy (bench/trim_observer.py)
            obs = w.start("bench.trim_observer", ["--params-file", str(GAINS)], "observer.log", env=env, timeout=150,
                          args=["--trim"] if variant == "trim" else [])
        else:
            obs = w.start("apo_ros.ros.observer_node", ["--params-file", str(GAINS)], "observer.log", env=env,
                          timeout=150)
        w.spin(30, lambda: w.sub.get_publisher_count() >= 1)
        plant = w.start("apo_ros.ros.plant_node", ["-p", f"rate:={rate}", "-p", f"duration:={duration}",
                                                   "-p", "wait_for_subscribers:=2", "-p", "wait_topics:=['y']",
                                                   "-p", "start_delay:=1.0"], "plant.log", timeout=150)
        w.spin(40, lambda: len(w.f_hat) > 3000)
        base = rss_kib(obs.proc.pid) / 1024
        cpu0 = cpu_seconds(obs.proc.pid)
        t_start = time.monotonic()
        count = 0 if variant == "noburst" else 300
        fl = w.start("bench.flood_node", [], "flood.log", args=["big", "--count", str(count), "--bytes", "8000000",
                                                                 "--linger", "4"], timeout=150)
        peak = base
        while fl.running():
            w.spin(0.1)
            peak = max(peak, rss_kib(obs.proc.pid) / 1024)
        res = json.loads([ln for ln in fl.output().splitlines() if ln.startswith("{")][-1])
        assert "XMLPARSER" not in obs.output(), obs.output()[-2000:]  # the variant's profile file was taken
        t_sent = time.monotonic() - (time.time_ns() - res["end_ns"]) * 1e-9  # the last 8 MB message, sent
        while time.monotonic() < t_sent + 5.0:
            w.spin(0.1)
            peak = max(peak, rss_kib(obs.proc.pid) / 1024)
        after5 = rss_kib(obs.proc.pid) / 1024
        cpu = cpu_seconds(obs.proc.pid) - cpu0
        behind5 = len(set(w.y) - set(w.f_hat))
        arr = [t for t in w.arrivals if t_start <= t <= t_sent + 5.0]
        gaps = [b - a for a, b in zip(arr, arr[1:])]
        w.spin(80, lambda: not plant.running())
        # the observer may still be behind: wait while its estimates keep coming (3 s without one ends it)
        t_plant, quiet, seen = time.monotonic(), time.monotonic(), len(w.f_hat)
        while time.monotonic() - quiet < 3.0 and time.monotonic() - t_plant < 60.0:
            w.spin(0.2)
            if len(w.f_hat) != seen:
                seen, quiet = len(w.f_hat), time.monotonic()
        y = set(w.y)
        est = len(y & set(w.f_hat))
        return dict(variant=variant, rate=rate, samples=len(y), estimated=est, share=est / max(1, len(y)),
                    behind_at_5s=behind5, max_gap_s=max(gaps) if gaps else None, sent=res.get("sent", 0),
                    burst_s=(res["end_ns"] - res["start_ns"]) * 1e-9 if res.get("sent") else 0.0,
                    rss_base=base, rss_peak=peak, rss_after5=after5, observer_cpu_s=cpu, load=os.getloadavg()[0],
                    taken=int(w.diag.get("oversized", -1)), missing=int(w.diag.get("missing", -1)))
    finally:
        w.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--variants", nargs="+", default=["noburst", "shipped", "cap5000", "max_samples100",
                                                      "max_samples1000", "realloc"])
    ap.add_argument("--name", default="burst_memory", help="the results' name in bench/results/ "
                    "(burst_memory_alloc: --variants shipped heap trim)")
    a = ap.parse_args()
    require_private_network()
    rows, domain = [], 60
    for r in range(a.rounds):
        for v in a.variants:
            with tempfile.TemporaryDirectory() as tmp:
                row = burst(v, domain, Path(tmp), a.rate)
            domain += 1
            row["round"] = r + 1
            rows.append(row)
            print(json.dumps(row), flush=True)
    md = [f"The plant at {a.rate:g} Hz, 300 x 8 MB on u; variants of the observer's Fast DDS reader settings "
          f"alternating, {a.rounds} rounds, on {os.cpu_count()} cores shared with other work (load: the 1-minute load "
          "average at the end of the run). noburst: the shipped settings without the burst (what the CPU allows).", "",
          "| round | variant | plant samples | estimated | not yet estimated 5 s after | longest f_hat gap | "
          "observer RSS MiB before / peak / 5 s after | 8 MB messages taken | observer CPU s | burst s | load |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    def gap(b):
        return "-" if b["max_gap_s"] is None else f"{b['max_gap_s']:.2f} s"

    md += [f"| {b['round']} | {b['variant']} | {b['samples']} | {100 * b['share']:.1f} % | {b['behind_at_5s']} | {gap(b)} | "
           f"{b['rss_base']:.0f} / {b['rss_peak']:.0f} / {b['rss_after5']:.0f} | {b['taken']} | "
           f"{b['observer_cpu_s']:.1f} | {b['burst_s']:.1f} | {b['load']:.1f} |" for b in rows]
    save(a.name, dict(rows=rows), "\n".join(md))


if __name__ == "__main__":
    main()
