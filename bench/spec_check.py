"""Benchmark - designs from a specification, checked by simulation (issue 25, acceptance 1-3).

The random n = 6 plant of docs/tuning.md#designing-from-a-specification (seed 7: 4 inputs of
which 3 are fault channels, 5 outputs) and the circuit, every step a command as a user runs it:

1. ``design random6.yaml --track-band 1.5 --detect 0.5``; ``simulate`` it over a noise-free
   1.2 rad/s sine of amplitude 1 on each channel in turn (f_hat RMSE / RMS(f) <= 10 %), and over
   steps of +-1.0 (twice the --detect size) on each channel at sensor noise 0.01 (each flagged
   within 200 ms, no false alarm in simulate's fault-free run, no wrong-actuator flag);
   ``design random6.yaml --track-band 1.5 --detect 0.2`` must exit 4 with the achievable figures.
2. and 3. ``montecarlo --check`` of that design and of the shipped circuit gains over
   ``--hours`` fault-free hours (40 s runs, theta moving through the box, sensor noise 0.01): the
   false-alarm rate's 95 % interval against the 1/h the thresholds were set for (it must hold 1,
   or lie below it by at most 3x); ``--runs`` steps per channel at 0.6 x and 1.2 x the report's
   smallest detectable fault (flagged within 1 s on <= 0.5 and >= 0.9 of them) and at the
   --detect size.

    .venv/bin/python bench/spec_check.py [--hours 10] [--runs 200] [--workers 2]
"""
from __future__ import annotations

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

from common import ROOT, save

PY = sys.executable


def cli(*args, timeout=7200):
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONWARNINGS="ignore")
    t = time.perf_counter()
    p = subprocess.run([PY, "-m", "apo_ros", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                       timeout=timeout, env=env)
    return p, time.perf_counter() - t


def scenario(path: Path, name: str, noise: float, faults: dict, duration: float) -> Path:
    import yaml

    path.write_text(yaml.safe_dump({"format": "apo_ros/scenario/1", "name": name, "duration": duration,
                                    "rate": 1000.0, "seed": 5, "noise": {"std": noise}, "faults": faults}))
    return path


def metric(text: str, what: str) -> list[float]:
    return [float(m) for m in re.findall(rf"{re.escape(what)}\s+(-?[0-9.]+)", text)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="apo_spec_check."))
    import yaml

    from apo_ros.sim.synthetic import draw_plant

    doc, _ = draw_plant(6, 4, np.random.default_rng(7), p=4, pf=3, min_visibility=0.0, max_condition=1e9)
    plant = tmp / "random6.yaml"
    plant.write_text(yaml.safe_dump(doc, sort_keys=False))
    labels = doc["labels"]["faults"]
    out: dict = {"plant": "random n=6 (draw_plant seed 7, p=4, pf=3)", "labels": labels}
    lines = []
    # -- acceptance 1 ----------------------------------------------------------------------------
    gains = tmp / "random6_spec.yaml"
    p, sec = cli("design", plant, "--track-band", "1.5", "--detect", "0.5", "-o", gains)
    assert p.returncode == 0, p.stderr
    rep = [x.strip() for x in p.stdout.splitlines() if x.startswith("  u") and "smallest detectable" in x]
    out["design"] = {"seconds": sec, "report": rep}
    sine = {lab: [{"start": 4.0 + 10 * k, "end": 14.0 + 10 * k, "signal": [{"sine": {"amplitude": 1.0, "omega": 1.2}}]}]
            for k, lab in enumerate(labels)}
    p, _ = cli("simulate", "--model", plant, "--scenario", scenario(tmp / "sine.yaml", "sine 1.2 rad/s", 0.0, sine, 36.0),
               "--apo-gains", gains, "--observers", "apo", "--out", tmp / "sim_sine")
    assert p.returncode == 0, p.stderr
    rel = [float(x) for x in re.findall(r"RMSE / RMS\(f\)\s+([0-9.]+)%", p.stdout)]
    steps = {lab: [{"start": 5.0 + 7 * k, "end": 12.0 + 7 * k, "signal": [{"constant": 1.0}]},
                   {"start": 26.0 + 4 * k, "end": 29.0 + 4 * k, "signal": [{"constant": -1.0}]}]
             for k, lab in enumerate(labels)}
    p, _ = cli("simulate", "--model", plant, "--scenario", scenario(tmp / "steps.yaml", "steps of 1.0", 0.01, steps, 40.0),
               "--apo-gains", gains, "--observers", "apo", "--out", tmp / "sim_steps")
    assert p.returncode == 0, p.stderr
    delays = metric(p.stdout, "detection delay [ms]")
    missed = p.stdout.count("missed")
    fa = [int(x) for x in re.findall(r"false alarms, f\d \(\w+\)\s+(\d+)", p.stdout)]
    wrong = [int(x) for x in re.findall(r"wrong-actuator flags in fault windows, f\d \(\w+\)\s+(\d+)", p.stdout)]
    bad = tmp / "bad.yaml"
    pb, _ = cli("design", plant, "--track-band", "1.5", "--detect", "0.2", "-o", bad)
    achievable = [x.strip() for x in pb.stderr.splitlines() if x.startswith("  u")]
    ok1 = (max(rel) <= 10.0 and len(delays) == 2 * len(labels) and not missed and max(delays) <= 200 and sum(fa) == 0
           and sum(wrong) == 0 and pb.returncode == 4 and not bad.exists() and bool(achievable))
    out["acceptance_1"] = {"ok": ok1, "sine_rmse_pct": rel, "step_delays_ms": delays, "false_alarms": fa,
                           "wrong_actuator": wrong, "infeasible_exit": pb.returncode, "achievable": achievable}
    lines += [f"**Acceptance 1** ({'holds' if ok1 else 'FAILS'}), random n=6 plant, `design --track-band 1.5 "
              f"--detect 0.5` ({sec:.1f} s):", "",
              f"* noise-free 1.2 rad/s sine on {', '.join(labels)}: f_hat RMSE / RMS(f) "
              f"{', '.join(f'{x:.2f} %' for x in rel)} (<= 10 %)",
              f"* steps of +-1.0 at sensor noise 0.01: flagged after {', '.join(f'{x:g}' for x in delays)} ms (<= 200), "
              f"{sum(fa)} false alarms in the fault-free 40 s run, {sum(wrong)} wrong-actuator flags",
              f"* `--track-band 1.5 --detect 0.2`: exit {pb.returncode}, no gains file; " + " / ".join(achievable), ""]
    # -- acceptance 2 and 3 ----------------------------------------------------------------------
    checks = {}
    for name, model, g in (("circuit (config/circuit_apo.yaml)", ROOT / "config" / "circuit.yaml",
                            ROOT / "config" / "circuit_apo.yaml"),
                           ("random n=6, --track-band 1.5 --detect 0.5", plant, gains)):
        p, sec = cli("montecarlo", model, g, "--check", "--runs", a.runs, "--fault-free-hours", a.hours,
                     "--check-scale", "0.6", "1.2", "-o", tmp / f"check_{len(checks)}", "--engine", "processes",
                     "--workers", a.workers)
        rec = json.loads((tmp / f"check_{len(checks)}" / "check.json").read_text())
        rec["seconds"] = sec
        rec["stdout"] = p.stdout
        checks[name] = rec
    out["checks"] = checks
    ok2 = all(c["rate_verdict"] in ("within", "below") for r in checks.values() for c in r["channels"])
    ok3 = True
    rows = ["| design | channel | false alarms in hours | rate /h [95 % CI] (target 1) | 0.6 x smallest: P [CI] "
            "(predicted) | 1.2 x smallest: P [CI] (predicted) | --detect size: P |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in checks.items():
        for c in r["channels"]:
            sz = {s["what"].split(" x ")[0] if " x " in s["what"] else "spec": s for s in c["sizes"]}
            lo, hi = sz.get("0.6"), sz.get("1.2")
            ok3 &= lo is not None and hi is not None and lo["probability"] <= 0.5 and hi["probability"] >= 0.9

            def cell(s):
                return "-" if s is None else (f"{s['probability']:.3f} [{s['ci'][0]:.3f}, {s['ci'][1]:.3f}] "
                                              f"({s['predicted'][0]:.2f}-{s['predicted'][1]:.2f}), size {s['size']:.4g}")
            spec = sz.get("spec")
            rows.append(f"| {name} | {c['label']} | {c['false_alarms']} in {r['fault_free_hours']:.2f} | "
                        f"{c['rate']:.3g} [{c['rate_ci'][0]:.3g}, {c['rate_ci'][1]:.3g}] ({c['rate_verdict']}) | "
                        f"{cell(lo)} | {cell(hi)} | "
                        + ("-" if spec is None else f"{spec['probability']:.3f} ({spec['hits']}/{spec['runs']}) at "
                           f"{spec['size']:g}") + " |")
    out["acceptance_2"], out["acceptance_3"] = ok2, ok3
    lines += [f"**Acceptance 2** ({'holds' if ok2 else 'FAILS'}): the measured false-alarm rate's interval holds "
              "the 1/h the analytic thresholds were set for, or lies below it by at most 3x. "
              f"**Acceptance 3** ({'holds' if ok3 else 'FAILS'}): steps of 1.2 x the report's smallest detectable fault "
              "flagged within 1 s with probability >= 0.9, 0.6 x it <= 0.5. `montecarlo --check` with "
              f"{a.hours:g} fault-free hours and {a.runs} steps per size and channel:", ""] + rows
    lines += ["", "`montecarlo --check`'s own lines:", ""] + [
        "    " + x for r in checks.values() for x in r["stdout"].splitlines() if x.startswith("  ")]
    lines += ["", f"{time.perf_counter() - t0:.0f} s in all ({a.workers} workers)."]
    save("spec_check", out, "\n".join(lines))


if __name__ == "__main__":
    main()
