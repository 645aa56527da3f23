"""Soak: the observer at 1 kHz for 10 minutes (not in CI). Zero dropped samples (the observer's
own counters) and resident memory growth <= 5 MB between the end of the first minute and the end.

    tools/netns.sh --private .venv/bin/python bench/soak.py [--minutes 10] [--rate 1000]
"""
import argparse
import time

from common import WatchedRun, require_private_network, rss_kib, save


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--domain", type=int, default=63)
    a = ap.parse_args()
    require_private_network()
    seconds = a.minutes * 60
    run = WatchedRun("/soak", a.rate, seconds, a.domain, seconds + 300, tag="soak")
    rss = []
    t0 = None
    next_sample = 0.0
    while run.plant.running():
        run.spin(0.2)
        if t0 is None and run.flowing():
            t0 = time.monotonic()
        if t0 is not None and time.monotonic() >= next_sample:
            rss.append((time.monotonic() - t0, rss_kib(run.obs.proc.pid)))
            next_sample = time.monotonic() + 10.0
            print(f"t={rss[-1][0]:6.0f} s  observer RSS {rss[-1][1] / 1024:.1f} MB  samples {run.last.get('samples')} "
                  f"missing {run.last.get('missing')} gaps {run.last.get('gaps')}", flush=True)
    rss.append((time.monotonic() - (t0 or time.monotonic()), rss_kib(run.obs.proc.pid)))
    counts = run.finish(wait=5.0)
    after_1min = [r for t, r in rss if t >= 60.0]
    growth_mb = (rss[-1][1] - after_1min[0]) / 1024 if after_1min else float("nan")
    ok = counts["ok"] and growth_mb <= 5.0
    res = dict(minutes=a.minutes, rate=a.rate, **dict(counts, ok=ok), rss_mb=[(t, r / 1024) for t, r in rss],
               rss_growth_mb=growth_mb)
    expected, dropped = counts["expected"], counts["dropped"]
    save("soak", res, f"Soak, {a.minutes:g} min at {a.rate:g} Hz: {'pass' if ok else 'FAIL'} - {res['estimated']} of {expected} "
         f"samples estimated ({dropped} dropped, missing {res['missing']}, gaps {res['gaps']}); observer RSS "
         f"{after_1min[0] / 1024 if after_1min else float('nan'):.1f} MB after 1 min, {rss[-1][1] / 1024:.1f} MB at the end "
         f"(growth {growth_mb:+.2f} MB, target <= 5 MB)")


if __name__ == "__main__":
    main()
