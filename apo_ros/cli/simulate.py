"""``simulate``: design -> plant -> the observers you ask for (APO, PIPO) over a scenario; metrics
table and Figures 2-5."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core.design import ApoOptions
from ..errors import ApoError, error_line
from ..io.gains import load_gains, require_model_match
from ..sim.metrics import metrics_table
from ..core.model import load_model
from ..io.paths import config_file
from ..core.pipo import PipoOptions
from ..sim.plots import paper_figures
from ..sim.scenario import load_scenario
from ..sim.simulation import simulate
from ..jobs.design import run_design
from .common import run_main

OBSERVERS = ("apo", "pipo")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="simulate", description=__doc__,
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--model", default=str(config_file("circuit.yaml")), help="plant model file")
    ap.add_argument("--scenario", help="scenario file (default: the paper scenario for the circuit, else the "
                    "generic one, docs/formats.md)")
    ap.add_argument("--observers", nargs="+", choices=OBSERVERS, default=list(OBSERVERS),
                    help="which observers to run; one that cannot be designed is reported and skipped")
    ap.add_argument("--apo-gains", help="use this APO gains file instead of designing with the defaults")
    ap.add_argument("--pipo-gains", help="use this PIPO gains file instead of designing with the defaults")
    ap.add_argument("--allow-model-mismatch", action="store_true",
                    help="run a gains file designed for another model anyway (with a warning)")
    ap.add_argument("--bandwidth", type=float, nargs="+", help="APO design: target bandwidth [rad/s] per fault channel")
    ap.add_argument("--noise-limit", type=float, help="APO design: fault-free f_hat RMS limit (design default)")
    ap.add_argument("--gain-scale", type=float, help="APO design, raw knob: Gamma = gain_scale I (switches the tuning off)")
    ap.add_argument("--sigma", type=float, help="APO design, raw knob: sigma (switches the tuning off)")
    ap.add_argument("--decay-rate", type=float, help="PIPO design: decay rate [1/s] (design default)")
    ap.add_argument("--noise-std", type=float, help="sensor noise std on y (default: the scenario's)")
    ap.add_argument("--d-amplitude", type=float, help="amplitude of the uniform disturbance d (default: the scenario's)")
    ap.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    ap.add_argument("--duration", type=float, help="duration [s] (default: the scenario's)")
    ap.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    ap.add_argument("--discretization", choices=("vertex", "exact"), default="vertex",
                    help="observer discretisation: blended per-vertex ZOH (fast) or exact per sample")
    ap.add_argument("--out", default="out/simulate", help="folder for the PNG figures")
    ap.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    model = load_model(a.model)
    sc = load_scenario(a.scenario, model).with_(noise_std=a.noise_std, d_amplitude=a.d_amplitude, rate=a.rate,
                                                duration=a.duration, seed=a.seed)
    observers, threshold_source = {}, {}
    for kind in a.observers:
        name, path = kind.upper(), getattr(a, f"{kind}_gains")
        if path:
            gf = load_gains(path)
            require_model_match(gf, model, str(path), a.allow_model_mismatch, lambda t: print(t, file=sys.stderr))
            observers[name] = (gf.gains, gf.detection)  # the file's thresholds, if it has them
            threshold_source[name] = f"from {path}" if gf.detection is not None else None
            print(f"{name}: gains from {path} (designed for model '{gf.model.name or '?'}')")
            rt = gf.runtime
            if rt.min_rate > 0 and sc.rate < rt.min_rate * (1 - 1e-9):
                print(f"{name}: warning: these gains are certified stable from {rt.min_rate:.4g} Hz (verified at "
                      f"{rt.verified_rate:.4g} Hz); this run is at {sc.rate:g} Hz", file=sys.stderr)
            continue
        opts = {k: v for k, v in dict(gain_scale=a.gain_scale, sigma=a.sigma, noise_limit=a.noise_limit,
                                      bandwidth=tuple(a.bandwidth) if a.bandwidth else None,
                                      sensor_noise=sc.noise_std or None, rate=sc.rate,
                                      discretization=a.discretization).items() if v is not None}
        pipo = PipoOptions(**({"decay_rate": a.decay_rate} if a.decay_rate is not None else {}), rate=sc.rate,
                           discretization=a.discretization)
        try:
            run = run_design(a.model, kind, ApoOptions(**opts), pipo)
        except ApoError as exc:
            if kind == "apo" and len(a.observers) == 1:
                raise
            print(f"{name}: skipped, it cannot be designed for this model: {error_line(exc)}", file=sys.stderr)
            continue
        s = run.result.solver
        print(f"{name}: designed, {s['name']} {s['status']} in {s['seconds']:.3f} s, verification passed")
        observers[name] = (run.result.gains, None)
        threshold_source[name] = None
    if not observers:
        print("error (design error): none of the observers asked for could be designed", file=sys.stderr)
        return 4
    print(f"scenario {sc.name}: {sc.duration:g} s at {sc.rate:g} Hz, noise std {sc.noise_text}, "
          f"d amplitude {sc.d_amplitude:g}, seed {sc.seed}, discretisation {a.discretization}")
    res = simulate(model, sc, observers, a.discretization)
    for name, run in res.runs.items():
        th = ", ".join(f"{v:.4g}" for v in run.detection.threshold)
        where = threshold_source[name] or f"from a fault-free calibration run (seed {res.calibration_seed})"
        print(f"{name}: detection thresholds [{th}] {where}")
    print(metrics_table({n: r.metrics for n, r in res.runs.items()}, {n: r.fault_free for n, r in res.runs.items()}))
    if not a.no_plots:
        files = paper_figures(Path(a.out), res.record.t, {n: dict(r=r.r, f_hat=r.f_hat, flags=r.flags) for n, r in res.runs.items()},
                              res.record.f, sc.windows, title=f"{sc.name}, noise std {sc.noise_text}",
                              channels=list(model.labels.faults), outputs=list(model.labels.outputs),
                              units=model.labels.units)
        print("figures: " + " ".join(str(f) for f in files))
    return 0


def entry() -> int:
    return run_main(main)


if __name__ == "__main__":
    sys.exit(entry())
