"""Benchmark 7 - the default tuning on plants other than the circuit (issue 9 acceptance).

Seeded random plants (``apo_ros.sim.synthetic.draw_plant``): n in {4, 6, 8} in turn, a quarter of
the states algebraic (singular E), h = 4 vertices, 3 inputs of which 2 are fault channels,
faults visible (sigma_min(S C F) >= 0.2, condition <= 10). For each plant the LMI finds
feasible: the default design with thresholds calibrated on a fault-free run at sensor noise
0.01, then the acceptance scenario (``synthetic.fault_scenario``: a step of 1.0 on the first
fault channel over [8, 15] s, a 0.5 rad/s sine of amplitude 1.0 from its crest on the second over
[20, 30] s; inputs are sines of amplitude 1.5), noise 0.01. Pass: every fault flagged within
200 ms, no false alarm in a separate 40 s fault-free run, no wrong-actuator flag, f_hat RMSE
<= 15 % of the fault's RMS. The same plants with the old default (raw gain_scale 10, sigma 50)
in the same run, for comparison.

    .venv/bin/python bench/any_plant.py [--plants 10] [--seed 12345]
"""
import argparse
import time
import warnings

import numpy as np

from common import save
from apo_ros.core.design import ApoOptions, design_apo
from apo_ros.errors import ApoError
from apo_ros.core.model import model_from_dict
from apo_ros.sim.scenario import scenario_from_dict
from apo_ros.sim.simulation import simulate
from apo_ros.sim.synthetic import draw_plant, fault_scenario, fault_visibility


def evaluate(model, doc, options):
    t0 = time.perf_counter()
    res = design_apo(model, options)
    seconds = time.perf_counter() - t0
    sc = scenario_from_dict(fault_scenario(doc), model)
    run = simulate(model, sc, {"APO": (res.gains, None)}).runs["APO"]
    fm = run.metrics.faults
    delays = [f.detection_delay for f in fm]
    rel = [f.rmse / f.f_rms for f in fm]
    fa, iso = int(run.fault_free.false_alarms.sum()), int(run.metrics.isolation_errors.sum())
    ok = all(d is not None and d <= 0.2 for d in delays) and fa == 0 and iso == 0 and max(rel) <= 0.15
    return dict(ok=bool(ok), delays_ms=[None if d is None else round(d * 1e3, 1) for d in delays],
                rmse_rel=[round(float(r), 4) for r in rel], false_alarms=fa, wrong_actuator=iso,
                thresholds=[round(float(t), 4) for t in run.detection.threshold],
                bandwidth=[round(float(b), 2) for b in res.tuning.bandwidth],
                noise=[round(float(x), 4) for x in res.tuning.noise(0.01)], mode=res.tuning.mode,
                design_s=round(seconds, 2), lmi_solves=res.solver.get("solves", 1))


def fmt(r):
    d = "/".join("missed" if x is None else f"{x:g}" for x in r["delays_ms"])
    e = "/".join(f"{100 * x:.1f}" for x in r["rmse_rel"])
    return (f"{'pass' if r['ok'] else 'FAIL'} | {d} | {e} | {r['false_alarms']} | {r['wrong_actuator']} | "
            f"{'/'.join(f'{b:g}' for b in r['bandwidth'])}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plants", type=int, default=10)
    ap.add_argument("--seed", type=int, default=12345)
    a = ap.parse_args()
    warnings.filterwarnings("ignore")
    rng = np.random.default_rng(a.seed)
    rows, results, drawn = [], [], 0
    while len(results) < a.plants:
        n = (4, 6, 8)[drawn % 3]
        drawn += 1
        doc, tries = draw_plant(n, 4, rng, p=3, pf=2)
        model = model_from_dict(doc, doc["name"])
        try:
            new = evaluate(model, doc, ApoOptions())
        except ApoError as exc:
            print(f"n={n}: the LMI is infeasible ({exc.message[:80]}): not counted")
            continue
        try:
            old = evaluate(model, doc, ApoOptions(sigma=50.0, gain_scale=10.0))
        except ApoError as exc:
            old = dict(ok=False, error=exc.message[:80])
        vis = fault_visibility(model)
        results.append(dict(n=n, visibility=[round(float(v), 3) for v in vis], default=new, old_default=old))
        k = len(results)
        rows.append(f"| {k} | {n} | {vis[-1]:.2f} / {vis[0]:.2f} | {fmt(new)} | {new['design_s']:g} s ({new['lmi_solves']}) | "
                    + (fmt(old) if "error" not in old else f"infeasible: {old['error']}") + " |")
        print(rows[-1], flush=True)
    passed = sum(r["default"]["ok"] for r in results)
    passed_old = sum(r["old_default"].get("ok", False) for r in results)
    table = "\n".join([
        f"Default tuning on {a.plants} seeded random plants (seed {a.seed}): **{passed}/{a.plants} pass** "
        f"(old default gain_scale 10, sigma 50: {passed_old}/{a.plants}).",
        "",
        "| # | n | sigma(S C F) min / max | default: pass | delays [ms] | RMSE / RMS [%] | false alarms | "
        "wrong actuator | bandwidth [rad/s] | design time (LMI solves) | old default: pass | delays [ms] | "
        "RMSE / RMS [%] | false alarms | wrong actuator | bandwidth [rad/s] |",
        "| " + " | ".join(["---"] * 16) + " |",
        *rows,
    ])
    save("any_plant", dict(seed=a.seed, plants=results, passed=passed, passed_old_default=passed_old), table)


if __name__ == "__main__":
    main()
