"""Seeded random plants and scenarios for them (no ROS): what the benchmarks and tests use to
try apo_ros on plants other than the paper's circuit, and a quick way to get a model file that
satisfies every assumption.

``random_plant`` draws an index-1 LPV descriptor model: a quarter of the states algebraic
(E = diag(I, 0), A22 = -2 I + a small perturbation), a stable, well-conditioned differential
part (random orthogonal similarity of a diagonal with eigenvalues in [-5, -0.5], plus a small
coupling), l = log2(h) scheduling parameters that move a few diagonal entries of A and one row
of R, q disturbances, p inputs of which the first p_f are fault channels (``labels.faults``),
and m = n_alg + p_f + q outputs (so that A4 holds). ``draw_plant`` redraws until every check of
the design tool passes.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ApoError
from .scenario import generic_document

__all__ = ["random_plant", "draw_plant", "fault_scenario", "fault_visibility"]


def _orthogonal(k: int, rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((k, k)))
    return q * np.sign(np.diag(r))


def random_plant(n: int, h: int, rng: np.random.Generator, p: int = 2, pf: int | None = None, q: int = 1,
                 name: str = "") -> dict:
    """A model document (``apo_ros/model/1``) for a random plant; see the module docstring."""
    pf = p if pf is None else pf
    if not 1 <= pf <= p:
        raise ValueError(f"need 1 <= pf <= p, got pf={pf}, p={p}")
    l = int(round(math.log2(h)))
    if 2 ** l != h:
        raise ValueError(f"h must be a power of two, got {h}")
    na = max(1, n // 4)
    r = n - na
    m = na + pf + q
    E = np.diag([1.0] * r + [0.0] * na)
    Qo = _orthogonal(r, rng)
    A0 = np.zeros((n, n))
    A0[:r, :r] = Qo @ np.diag(-rng.uniform(0.5, 5.0, r)) @ Qo.T + 0.1 * rng.standard_normal((r, r)) / np.sqrt(r)
    A0[:r, r:] = 0.5 * rng.standard_normal((r, na)) / np.sqrt(na)
    A0[r:, :r] = 0.5 * rng.standard_normal((na, r)) / np.sqrt(r)
    A0[r:, r:] = -2.0 * np.eye(na) + 0.3 * rng.standard_normal((na, na)) / np.sqrt(na)
    A = {"constant": A0.tolist()}
    R = {"constant": rng.standard_normal((n, q)).tolist()}
    params = []
    for j in range(l):
        Aj = np.zeros((n, n))
        idx = rng.choice(r, size=min(3, r), replace=False)
        Aj[idx, idx] = -0.5 * rng.random(len(idx))
        A[f"t{j}"] = Aj.tolist()
        Rj = np.zeros((n, q))
        Rj[rng.integers(0, n)] = rng.standard_normal(q)
        R[f"t{j}"] = Rj.tolist()
        params.append({"name": f"t{j}", "min": -1.0, "max": 1.0})
    inputs = [f"u{k + 1}" for k in range(p)]
    doc = {
        "format": "apo_ros/model/1",
        "name": name or f"random n={n} h={h} p={p} p_f={pf}",
        "parameters": params,
        "labels": {"inputs": inputs, "faults": inputs[:pf]},
        "E": E.tolist(), "A": A, "B": rng.standard_normal((n, p)).tolist(),
        "C": (rng.standard_normal((m, n)) / np.sqrt(n)).tolist(),
        "H": rng.standard_normal((m, q)).tolist(), "R": R,
    }
    return doc


def fault_visibility(model) -> np.ndarray:
    """Singular values of S C F (largest first): how strongly each fault direction shows in the
    decoupled outputs. Their ratio is the conditioning the fault estimate's noise suffers from."""
    from ..core.decoupling import compute_decoupling

    dec = compute_decoupling(model)
    return np.linalg.svd(dec.S @ model.C @ model.polytope().F[0], compute_uv=False)


def draw_plant(n: int, h: int, rng: np.random.Generator, max_tries: int = 500, max_condition: float = 10.0,
               min_visibility: float = 0.2, **kw) -> tuple[dict, int]:
    """(model document, number of draws) of the first random plant that passes every check and
    whose faults are visible: the singular values of S C F are at least ``min_visibility`` (a
    unit fault moves the decoupled outputs by 20 sensor-noise std at noise 0.01) and within a
    factor ``max_condition`` of each other. A plant whose faults barely show in its outputs is
    a different test: its estimate is noisy at any tuning (``design`` then reports a low
    noise-limited bandwidth)."""
    from ..core.checks import run_checks
    from ..core.decoupling import compute_decoupling
    from ..core.model import model_from_dict

    for tries in range(1, max_tries + 1):
        doc = random_plant(n, h, rng, **kw)
        try:
            model = model_from_dict(doc, doc["name"])
            if run_checks(model, compute_decoupling(model)).ok:
                s = fault_visibility(model)
                if s[-1] >= min_visibility and s[0] <= max_condition * s[-1]:
                    return doc, tries
        except ApoError:
            continue
    raise RuntimeError(f"no random plant with n={n}, h={h} passed the checks in {max_tries} draws")


def fault_scenario(doc: dict, amplitude: float = 1.0, sine_omega: float = 0.5, noise_std: float = 0.01,
                   duration: float = 40.0, rate: float = 1000.0, seed: int = 1) -> dict:
    """The acceptance scenario for a plant document: ``scenario.generic_document`` with a step
    of ``amplitude`` on the first fault channel over [8, 15] s and a slow sine (``sine_omega``
    rad/s, from its crest) on the second over [20, 30] s, sensor noise ``noise_std``."""
    lab = doc["labels"]
    out = generic_document(lab["inputs"], lab.get("faults", lab["inputs"]), doc.get("parameters", []),
                           amplitude=amplitude, sine_omega=sine_omega, noise_std=noise_std, duration=duration,
                           rate=rate, seed=seed)
    out["name"] = "step and slow sine"
    return out
