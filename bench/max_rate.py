"""Benchmark 2 - the highest sample rate the observer sustains for 30 s with zero dropped
samples, per executor option. A rate passes when the observer's own counters (from its last
/diagnostics) show every plant sample estimated, none missing, no gap. Target: >= 2 kHz.

    tools/netns.sh --private .venv/bin/python bench/max_rate.py [--seconds 30] [--rates 1000 2000 3000 4000]
"""
import argparse
import time

from common import WatchedRun, cpu_seconds, require_private_network, save


def trial(rate: float, seconds: float, executor: str, domain: int) -> dict:
    run = WatchedRun("/rate", rate, seconds, domain, 600, ["-p", f"executor:={executor}"], tag="rate")
    cpu = None  # (observer, plant CPU seconds, time) once samples flow
    while run.plant.running():
        run.spin(0.1)
        if cpu is None and run.flowing():
            cpu = (cpu_seconds(run.obs.proc.pid), cpu_seconds(run.plant.proc.pid), time.monotonic())
        if cpu is not None and len(cpu) == 3 and time.monotonic() - cpu[2] > seconds * 0.8:
            cpu = ((cpu_seconds(run.obs.proc.pid) - cpu[0]) / (time.monotonic() - cpu[2]),
                   (cpu_seconds(run.plant.proc.pid) - cpu[1]) / (time.monotonic() - cpu[2]))
    res = dict(rate=rate, executor=executor, **run.finish(wait=3.0))
    if cpu is not None and len(cpu) == 2:
        res["observer_cpu_share"], res["plant_cpu_share"] = cpu
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[1000.0, 2000.0, 2500.0, 3000.0, 4000.0, 5000.0])
    ap.add_argument("--executor", nargs="+", default=["events", "single"], choices=["events", "single"])
    ap.add_argument("--domain", type=int, default=62)
    a = ap.parse_args()
    require_private_network()
    runs, best = [], {}
    for ex in a.executor:
        best[ex] = 0.0
        for rate in sorted(a.rates):
            r = trial(rate, a.seconds, ex, a.domain)
            runs.append(r)
            print(f"{ex:7s} {rate:7.0f} Hz: {'ok' if r['ok'] else 'DROPS'} ({r['estimated']} of {r['expected']}, "
                  f"missing {r['missing']}, gaps {r['gaps']})", flush=True)
            if not r["ok"]:
                break
            best[ex] = rate
    rows = ["| executor | highest rate with zero drops over %g s | observer CPU there | first failing rate |" % a.seconds,
            "| --- | --- | --- | --- |"]
    for ex in a.executor:
        fails = [r for r in runs if r["executor"] == ex and not r["ok"]]
        fail = f"{fails[0]['rate']:.0f} Hz ({fails[0]['dropped']} of {fails[0]['expected']} dropped)" if fails else "none tried"
        okr = [r for r in runs if r["executor"] == ex and r["ok"] and r["rate"] == best[ex]]
        cpu = f"{okr[0]['observer_cpu_share']:.0%}" if okr and okr[0].get("observer_cpu_share") is not None else "-"
        rows.append(f"| {ex} | {best[ex]:.0f} Hz | {cpu} | {fail} |")
    save("max_rate", {"runs": runs, "best": best}, "Max sustained sample rate (target >= 2 kHz)\n\n" + "\n".join(rows))


if __name__ == "__main__":
    main()
