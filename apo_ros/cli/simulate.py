"""``simulate``: design -> plant -> APO and PIPO over a scenario; metrics table and Figures 2-5."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..design import ApoOptions
from ..gains import load_gains
from ..metrics import metrics_table
from ..model import load_model
from ..pipo import PipoOptions
from ..plots import paper_figures
from ..scenario import load_scenario
from ..simulation import simulate
from ..workflow import run_design
from .common import run_main

DEFAULT_MODEL = "config/circuit.yaml"


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="simulate", description=__doc__)
    ap.add_argument("--model", default=DEFAULT_MODEL, help=f"plant model file (default {DEFAULT_MODEL})")
    ap.add_argument("--scenario", help="scenario file (default: the paper scenario)")
    ap.add_argument("--apo-gains", help="use this APO gains file instead of designing with the defaults")
    ap.add_argument("--pipo-gains", help="use this PIPO gains file instead of designing with the defaults")
    ap.add_argument("--gain-scale", type=float, help="APO gain scale for the design (default: the design default)")
    ap.add_argument("--sigma", type=float, help="APO sigma for the design")
    ap.add_argument("--decay-rate", type=float, help="PIPO decay rate for the design")
    ap.add_argument("--noise-std", type=float, help="sensor noise std on y (overrides the scenario)")
    ap.add_argument("--d-amplitude", type=float, help="amplitude of the uniform disturbance d (overrides the scenario)")
    ap.add_argument("--rate", type=float, help="sample rate [Hz] (overrides the scenario)")
    ap.add_argument("--duration", type=float, help="duration [s] (overrides the scenario)")
    ap.add_argument("--seed", type=int, help="random seed (overrides the scenario)")
    ap.add_argument("--discretization", choices=("vertex", "exact"), default="vertex")
    ap.add_argument("--out", default="out/simulate", help="folder for the PNG figures (default out/simulate)")
    ap.add_argument("--no-plots", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    model = load_model(a.model)
    sc = load_scenario(a.scenario, model).with_(noise_std=a.noise_std, d_amplitude=a.d_amplitude, rate=a.rate,
                                                duration=a.duration, seed=a.seed)
    observers = {}
    for name, path in (("APO", a.apo_gains), ("PIPO", a.pipo_gains)):
        if path:
            gf = load_gains(path)
            observers[name] = (gf.gains, gf.detection)  # the file's thresholds, if it has them
            print(f"{name}: gains from {path}")
        else:
            apo = ApoOptions(**{k: v for k, v in dict(gain_scale=a.gain_scale, sigma=a.sigma).items() if v is not None})
            pipo = PipoOptions(**({"decay_rate": a.decay_rate} if a.decay_rate is not None else {}))
            run = run_design(a.model, name.lower(), apo, pipo)
            s = run.result.solver
            print(f"{name}: designed, {s['name']} {s['status']} in {s['seconds']:.3f} s, verification passed")
            observers[name] = (run.result.gains, None)
    print(f"scenario {sc.name}: {sc.duration:g} s at {sc.rate:g} Hz, noise std {sc.noise_std:g}, "
          f"d amplitude {sc.d_amplitude:g}, seed {sc.seed}, discretisation {a.discretization}")
    res = simulate(model, sc, observers, a.discretization)
    for name, run in res.runs.items():
        th = ", ".join(f"{v:.4g}" for v in run.detection.threshold)
        print(f"{name}: detection thresholds [{th}] from a fault-free run (seed {sc.seed + 1000})")
    print(metrics_table({n: r.metrics for n, r in res.runs.items()}, {n: r.fault_free for n, r in res.runs.items()}))
    if not a.no_plots:
        windows = [(w.actuator, w.start, w.end) for w in sc.faults]
        files = paper_figures(Path(a.out), res.record.t, {n: dict(r=r.r, f_hat=r.f_hat, flags=r.flags) for n, r in res.runs.items()},
                              res.record.f, windows, title=f"{sc.name}, noise std {sc.noise_std:g}")
        print("figures: " + " ".join(str(f) for f in files))
    return 0


def entry() -> int:
    return run_main(main)


if __name__ == "__main__":
    sys.exit(entry())
