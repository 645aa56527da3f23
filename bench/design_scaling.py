"""Benchmark 4 - design scaling: wall time (checks + T1/T2/S + LMI + verification) and verified
fraction on random models that satisfy the assumptions, n in {4, 8, 16, 32} x h in {4, 8, 16},
Clarabel against SCS in the same run. Target: n = 32, h = 16 verified in <= 30 s.

    .venv/bin/python bench/design_scaling.py [--instances 3] [--n 4 8 16 32] [--h 4 8 16]

Random model (apo_ros.sim.synthetic.random_plant): a quarter of the states algebraic (E = diag(I, 0), A22 well conditioned), a
stable, well-conditioned A(θ) (see random_model) with l = log2(h) parameters, p = 2 actuators,
q = 1 disturbance, m = n_alg + p + q outputs; drawn again until every check of the design tool
passes (the draws that fail are counted). SCS gets at most 120 s per solve. The problem's structure is used as in the tool: (34) solved by parametrisation, (35)
as one null-space equality per distinct F, P fixed, the Ξ blocks balanced by diag(I, sqrt σ);
`eliminated` also removes the gains W~_i by the projection lemma (LMIs in Q alone, of sizes p
and n + p - (m - q), then one small LMI per vertex for W~_i), `joint` is the direct form.
"""
import argparse
import statistics
import time
import warnings

import numpy as np

from common import save
from apo_ros.core.checks import run_checks
from apo_ros.core.decoupling import compute_decoupling
from apo_ros.core.design import ApoOptions, design_apo
from apo_ros.errors import ApoError
from apo_ros.core.model import model_from_dict
from apo_ros.sim.synthetic import random_plant


def random_model(n: int, h: int, rng: np.random.Generator, p: int = 2, q: int = 1):
    """``apo_ros.sim.synthetic.random_plant`` (the generator the any-plant benchmark uses), as a model."""
    doc = random_plant(n, h, rng, p=p, q=q, name=f"random n={n} h={h}")
    return model_from_dict(doc, doc["name"])


def draw(n, h, rng):
    tries = 0
    while True:
        tries += 1
        model = random_model(n, h, rng)
        try:
            if run_checks(model, compute_decoupling(model)).ok:
                return model, tries
        except ApoError:
            pass


def options(solver: str, formulation: str) -> ApoOptions:
    """One LMI solve per design: the raw knobs (sigma 50, gain_scale 10), or for 'decoupled' a
    fixed bandwidth and loop shape (the default tuning repeats such a solve 8-24 times while it
    searches for the noise-limited bandwidths; see bench/any_plant.py for its design times)."""
    if formulation == "decoupled":
        return ApoOptions(solver=solver, structure="decoupled", bandwidth=(10.0,), proportional=0.35)
    return ApoOptions(solver=solver, formulation=formulation, sigma=50.0, gain_scale=10.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--instances", type=int, default=3)
    ap.add_argument("--n", type=int, nargs="+", default=[4, 8, 16, 32])
    ap.add_argument("--h", type=int, nargs="+", default=[4, 8, 16])
    ap.add_argument("--solvers", nargs="+", default=["CLARABEL/joint", "CLARABEL/eliminated", "CLARABEL/decoupled",
                                                     "SCS/joint"],
                    help="SOLVER/FORMULATION pairs (decoupled: the joint form with the decoupling constraints)")
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args()
    warnings.filterwarnings("ignore")
    from apo_ros.core import design

    design.SOLVER_SETTINGS["SCS"] = dict(time_limit_secs=120.0)
    rng = np.random.default_rng(a.seed)
    runs = []
    for n in a.n:
        for h in a.h:
            models = [draw(n, h, rng) for _ in range(a.instances)]
            for solver in a.solvers:
                times, verified, statuses = [], 0, []
                for model, _ in models:
                    t0 = time.perf_counter()
                    name, formulation = solver.split("/")
                    try:
                        res = design_apo(model, options(name, formulation))
                        ok = res.verification.ok
                        statuses.append(res.solver["status"])
                    except ApoError as exc:
                        ok = False
                        statuses.append(type(exc).__name__)
                    times.append(time.perf_counter() - t0)
                    verified += ok
                runs.append(dict(n=n, h=h, solver=solver, instances=len(models), verified=verified,
                                 median_s=statistics.median(times), max_s=max(times), statuses=statuses,
                                 draws=[t for _, t in models]))
                print(f"n={n:2d} h={h:2d} {solver:8s}: {verified}/{len(models)} verified, median {statistics.median(times):6.2f} s, "
                      f"max {max(times):6.2f} s {statuses}", flush=True)
    rows = ["| n | h | " + " | ".join(f"{s} verified / median s / max s" for s in a.solvers) + " |",
            "| --- | --- | " + " | ".join("---" for _ in a.solvers) + " |"]
    for n in a.n:
        for h in a.h:
            cells = []
            for s in a.solvers:
                r = next(x for x in runs if x["n"] == n and x["h"] == h and x["solver"] == s)
                cells.append(f"{r['verified']}/{r['instances']} / {r['median_s']:.2f} / {r['max_s']:.2f}")
            rows.append(f"| {n} | {h} | " + " | ".join(cells) + " |")
    save("design_scaling", {"runs": runs}, "Design scaling, random models (target: n = 32, h = 16 verified in <= 30 s)\n\n"
         + "\n".join(rows))


if __name__ == "__main__":
    main()
