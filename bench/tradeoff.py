"""Benchmark 5 - estimation trade-off on the paper scenario with sensor noise std 0.01: f1 RMSE in
its window [9, 15] s against the fault-free f_hat noise RMS (a separate 40 s fault-free run,
worst actuator), over a sweep of the tuning knob - gain_scale for the APO, decay_rate for the
PIPO. Pareto plot (PNG) and table. Target: a shipped APO setting with f1 RMSE <= 0.35 at
fault-free noise RMS <= 0.07.

    .venv/bin/python bench/tradeoff.py [--apo 1 2 3 5 7 10 15 20 30 50] [--pipo 5 10 15 20 25 30 40 50]
"""
import argparse
import warnings

import numpy as np

from common import ROOT, RESULTS, save
from apo_ros.core.design import ApoOptions, design_apo
from apo_ros.errors import ApoError
from apo_ros.core.model import load_model
from apo_ros.core.observer import ObserverCore
from apo_ros.core.pipo import PipoOptions, design_pipo
from apo_ros.sim.scenario import load_scenario, run_plant
from apo_ros.sim.simulation import VALIDATION_SEED_OFFSET


def point(gains, faulty, free):
    t = faulty.t
    fh = ObserverCore(gains, "vertex").run_batch(faulty.t_ns, faulty.u, faulty.y, faulty.theta)[2]
    sel = (t >= 9.0) & (t <= 15.0)
    rmse = float(np.sqrt(np.mean((fh[sel, 0] - faulty.f[sel, 0]) ** 2)))
    fh0 = ObserverCore(gains, "vertex").run_batch(free.t_ns, free.u, free.y, free.theta)[2]
    quiet = free.t >= 2.0
    noise = np.sqrt(np.mean(fh0[quiet] ** 2, axis=0))
    return rmse, float(noise.max()), noise.tolist()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--apo", type=float, nargs="+", default=[1, 2, 3, 5, 7, 10, 15, 20, 30, 50])
    ap.add_argument("--pipo", type=float, nargs="+", default=[5, 10, 15, 20, 25, 30, 40, 50])
    a = ap.parse_args()
    warnings.filterwarnings("ignore")
    model = load_model(ROOT / "config" / "circuit.yaml")
    sc = load_scenario(None, model).with_(noise_std=0.01)
    faulty = run_plant(model, sc)
    free = run_plant(model, sc.without_faults().with_(seed=sc.seed + VALIDATION_SEED_OFFSET))
    shipped = ApoOptions().gain_scale
    rows, data = [], {"APO": [], "PIPO": []}
    for gs in a.apo:
        r = point(design_apo(model, ApoOptions(gain_scale=gs)).gains, faulty, free)
        data["APO"].append((gs,) + r)
    infeasible = []
    for dr in a.pipo:
        try:
            r = point(design_pipo(model, PipoOptions(decay_rate=dr)).gains, faulty, free)
        except ApoError as exc:
            print(f"PIPO decay_rate = {dr:g}: {exc}")
            infeasible.append(f"decay_rate = {dr:g}")
            continue
        data["PIPO"].append((dr,) + r)
    rows = ["| observer | knob | f1 RMSE [9, 15] s | fault-free f_hat noise RMS (worst actuator) | per actuator |",
            "| --- | --- | --- | --- | --- |"]
    for name, knob in (("APO", "gain_scale"), ("PIPO", "decay_rate")):
        for k, rmse, noise, per in data[name]:
            mark = " (shipped)" if (name == "APO" and k == shipped) or (name == "PIPO" and k == PipoOptions().decay_rate) else ""
            rows.append(f"| {name} | {knob} = {k:g}{mark} | {rmse:.3f} | {noise:.4f} | {', '.join(f'{x:.4f}' for x in per)} |")
    rows += [f"| PIPO | {x} | infeasible | - | - |" for x in infeasible]
    ok = [d for d in data["APO"] if d[0] == shipped and d[1] <= 0.35 and d[2] <= 0.07]
    verdict = ("shipped APO setting meets the target" if ok else "shipped APO setting misses the target")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for name, mk in (("APO", "o-"), ("PIPO", "s-")):
        xs = [d[2] for d in data[name]]
        ys = [d[1] for d in data[name]]
        ax.plot(xs, ys, mk, label=name)
        for d in data[name]:
            ax.annotate(f"{d[0]:g}", (d[2], d[1]), fontsize=7, textcoords="offset points", xytext=(4, 3))
    s = [d for d in data["APO"] if d[0] == shipped]
    if s:
        ax.plot([s[0][2]], [s[0][1]], "r*", ms=14, label=f"shipped APO (gain_scale {shipped:g})")
    ax.axhline(0.35, color="0.6", ls="--", lw=0.8)
    ax.axvline(0.07, color="0.6", ls="--", lw=0.8)
    ax.set_xlabel("fault-free f_hat noise RMS (worst actuator)")
    ax.set_ylabel("f1 RMSE over [9, 15] s")
    ax.set_yscale("log")
    ax.set_title("APO vs PIPO, paper scenario, sensor noise std 0.01")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "tradeoff.png", dpi=110)
    save("tradeoff", {"data": data, "verdict": verdict},
         "Estimation trade-off (noise std 0.01; target f1 RMSE <= 0.35 at noise RMS <= 0.07): " + verdict
         + "\n\n" + "\n".join(rows) + "\n\n![Pareto](tradeoff.png)")


if __name__ == "__main__":
    main()
