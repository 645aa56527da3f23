"""Benchmark - is the default (and a specification's) choice on the trade-off front? (issue 25)

For every plant: the shipped models (config/*.yaml with a design, examples/models/*.yaml), the
random n = 6 plant of docs/tuning.md#designing-from-a-specification (seed 7: 4 inputs of which 3
are fault channels, 5 outputs) and the ten seeded random plants of bench/any_plant.py. Each gets

* the default design (no option),
* a specification design: ``--track-band`` the default's slowest 10 % tracking band, ``--detect``
  twice the largest smallest-detectable fault of the default's report,
* a sweep over ``--bandwidth`` (one value for every channel, 1 to 100 rad/s, 15 values
  log-spaced) and ``--proportional`` (0.03, 0.1, 0.35, 1.1, or not given: the design picks κ per
  channel), each point exactly what ``design --bandwidth B [--proportional K]`` gives (the
  structure left to ``auto``: the decoupled loops wherever they apply),
* and the other structure ``design`` offers, the classic LMI (``--structure classic
  --bandwidth B``) at the same bandwidths,

all at the default rate (1 kHz) and sensor noise 0.01, each figure at the sample rate (the
design's own report: the 10 % tracking band and the fault-free f_hat RMS per channel). A sweep
point counts when ``design`` would accept it (verified, stable at the rate).

* **front**: a design is on the front when no sweep point has a higher band on every channel at
  no more noise on every channel (0.1 % tolerances).
* **acceptance 4**: the default's slowest channel tracks at least 0.8x as far as the best point
  of the ``--bandwidth`` x ``--proportional`` sweep (by its slowest channel) whose noise stays
  within the default noise limit on every channel (0.048, with the tuning's own 3 % tolerance)
  and whose bandwidth is within the default's ``--max-bandwidth`` (50 rad/s). The same ratio is
  shown against every point with the classic LMI's too (the structures ``design`` offers),
  against the points of either that keep faults isolated (crosstalk <= 5 %, what the default
  requires of a classic design) and against the whole sweep (to 100 rad/s: a plant whose noise
  is far below the limit stops at --max-bandwidth).

    .venv/bin/python bench/spec_front.py [--workers 2] [--plants 10]
"""
from __future__ import annotations

import argparse
import glob
import time
import warnings
from multiprocessing import Pool

import numpy as np

from common import ROOT, save

KAPPAS = (0.03, 0.1, 0.35, 1.1, None)  # None: --bandwidth alone, the design picks kappa per channel
BANDS = tuple(float(b) for b in np.geomspace(1.0, 100.0, 15))
TOL = 1e-3


def plants(n_random: int, seed: int):
    """(name, kind, source) of every plant: a file path, or ("draw", args) for a random one."""
    out = []
    for path in sorted(glob.glob(str(ROOT / "config" / "circuit*.yaml"))):
        if not path.endswith(("_apo.yaml", "_pipo.yaml")):
            out.append((f"shipped {path[len(str(ROOT)) + 1:]}", "file", path))
    for path in sorted(glob.glob(str(ROOT / "examples" / "models" / "*.yaml"))):
        out.append((f"shipped {path[len(str(ROOT)) + 1:]}", "file", path))
    out.append(("random n=6, 3 faults (seed 7, docs/tuning.md)", "n6", 7))
    out += [(f"random #{k + 1} (bench/any_plant.py)", "any", (seed, k)) for k in range(n_random)]
    return out


def load(kind, src):
    from apo_ros.core.model import load_model, model_from_dict
    from apo_ros.sim.synthetic import draw_plant

    if kind == "file":
        return load_model(src)
    if kind == "n6":
        doc, _ = draw_plant(6, 4, np.random.default_rng(src), p=4, pf=3, min_visibility=0.0, max_condition=1e9)
        return model_from_dict(doc, doc["name"])
    seed, k = src  # bench/any_plant.py's k-th plant whose default design is feasible
    from apo_ros.core.design import ApoOptions, design_apo
    from apo_ros.errors import ApoError

    rng = np.random.default_rng(seed)
    drawn = got = 0
    while True:
        n = (4, 6, 8)[drawn % 3]
        drawn += 1
        doc, _ = draw_plant(n, 4, rng, p=3, pf=2)
        m = model_from_dict(doc, doc["name"])
        try:
            design_apo(m, ApoOptions())
        except ApoError:
            continue
        if got == k:
            return m
        got += 1


def figures(res):
    """(accepted, tracking per channel, noise per channel, mode) of a design's own report."""
    tu = res.tuning
    if not res.verification.ok or tu.discrete is None:
        return False, None, None, tu.mode
    return True, np.asarray(tu.discrete.tracking, float), np.asarray(tu.noise(), float), tu.mode


def crosstalk(res) -> float:
    """The largest |f_hat_j / f_k|, j != k, at the sample rate (any frequency)."""
    return float(res.tuning.discrete.crosstalk)


def dominated_by(trk, noise, sweep):
    """The sweep points with a higher band on every channel at no more noise on every channel."""
    return [p for p in sweep if np.all(p["tracking"] > trk * (1 + TOL)) and np.all(p["noise"] <= noise * (1 + TOL))]


def one(item):
    name, kind, src = item
    warnings.filterwarnings("ignore")
    from apo_ros.core.design import CLASSIC_CROSSTALK, NOISE_RTOL, ApoOptions, Specification, design_apo
    from apo_ros.core.detectability import analyse_detectability
    from apo_ros.errors import ApoError

    t0 = time.perf_counter()
    model = load(kind, src)
    out = {"plant": name, "n": model.n, "pf": model.pf}
    try:
        t = time.perf_counter()
        d = design_apo(model, ApoOptions())
        out["default_s"] = time.perf_counter() - t
    except ApoError as exc:
        return dict(out, error=f"default design: {exc}")
    ok, trk, noise, mode = figures(d)
    if not ok:
        return dict(out, error="the default design is refused: " + "; ".join(f[0] for f in d.verification.failures))
    # with the threshold floor design applies (--threshold-floor, 0.01): the smallest detectable size the
    # default's own report prints (without it the vehicle's was 4.5x too small, and its spec refused)
    det = analyse_detectability(model, d.gains, 1000.0, 0.01, figures=d.tuning.discrete, decoupling=d.decoupling,
                                floor=Specification().floor)
    out["default"] = {"tracking": trk, "noise": noise, "mode": mode, "smallest": det.smallest, "crosstalk": crosstalk(d),
                      "kappa": None if d.tuning.loops is None else np.asarray(d.tuning.loops.proportional)}
    spec = Specification((round(float(trk.min()), 3),), (round(2 * float(det.smallest.max()), 4),))
    try:
        t = time.perf_counter()
        s = design_apo(model, ApoOptions(spec=spec))
        out["spec_s"] = time.perf_counter() - t
        sok, strk, snoise, smode = figures(s)
        out["spec"] = {"track_band": spec.track_band[0], "detect": spec.detect[0], "ok": sok, "tracking": strk,
                       "noise": snoise, "mode": smode}
    except ApoError as exc:
        out["spec"] = {"track_band": spec.track_band[0], "detect": spec.detect[0], "ok": False, "error": str(exc)}
    sweep = []
    shapes = [("auto", k) for k in KAPPAS] + [("classic", None)]
    for structure, kappa in shapes:
        for B in BANDS:
            try:
                r = design_apo(model, ApoOptions(bandwidth=(B,), proportional=kappa, structure=structure))
            except ApoError:
                continue
            pok, ptrk, pnoise, pmode = figures(r)
            if pok:
                kap = None if r.tuning.loops is None else [round(float(x), 3) for x in r.tuning.loops.proportional]
                sweep.append({"structure": structure, "kappa": kappa, "bandwidth": B, "tracking": ptrk,
                              "noise": pnoise, "mode": pmode, "crosstalk": crosstalk(r), "kappa_used": kap})
    out["sweep_points"] = len(sweep)
    out["sweep_tried"] = len(shapes) * len(BANDS)
    lim = ApoOptions().noise_limit * (1 + NOISE_RTOL)
    top = ApoOptions().max_bandwidth
    within = [p for p in sweep if np.all(p["noise"] <= lim)]
    capped = [p for p in within if p["bandwidth"] <= top * (1 + TOL)]
    knobs = [p for p in capped if p["structure"] == "auto"]  # the --bandwidth x --proportional sweep
    best_knobs = max(knobs, key=lambda p: p["tracking"].min()) if knobs else None
    out["best_knobs"] = best_knobs
    out["ratio_knobs"] = float(trk.min() / best_knobs["tracking"].min()) if best_knobs else float("nan")
    isolated = [p for p in capped if p["crosstalk"] <= CLASSIC_CROSSTALK]
    best_iso = max(isolated, key=lambda p: p["tracking"].min()) if isolated else None
    out["best_isolated"] = best_iso
    out["ratio_isolated"] = float(trk.min() / best_iso["tracking"].min()) if best_iso else float("nan")
    best = max(capped, key=lambda p: p["tracking"].min()) if capped else None
    best_any = max(within, key=lambda p: p["tracking"].min()) if within else None
    out["best"], out["best_uncapped"] = best, best_any
    out["ratio"] = float(trk.min() / best["tracking"].min()) if best else float("nan")
    out["ratio_uncapped"] = float(trk.min() / best_any["tracking"].min()) if best_any else float("nan")
    out["default_dominated_by"] = dominated_by(trk, noise, sweep)
    # within the default's --max-bandwidth: a limit of the default tuning like the noise limit
    out["default_dominated_within_cap"] = dominated_by(trk, noise, [p for p in sweep if p["bandwidth"] <= top * (1 + TOL)])
    if out["spec"].get("ok"):
        out["spec_dominated_by"] = dominated_by(out["spec"]["tracking"], out["spec"]["noise"], sweep)
    out["seconds"] = time.perf_counter() - t0
    return out


def v(x, f="{:.3g}"):
    return "/".join(f.format(float(a)) for a in np.atleast_1d(x))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--plants", type=int, default=10, help="random plants of bench/any_plant.py")
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--table-only", action="store_true",
                    help="no designs: the table again from bench/results/spec_front.json's rows")
    a = ap.parse_args()
    t0 = time.perf_counter()
    if a.table_only:
        import json

        saved = json.loads((ROOT / "bench" / "results" / "spec_front.json").read_text())
        rows, elapsed, a.workers = saved["rows"], saved["seconds"], saved["workers"]
    else:
        items = plants(a.plants, a.seed)
        with Pool(a.workers) as pool:
            rows = pool.map(one, items, chunksize=1)
        elapsed = time.perf_counter() - t0
    from apo_ros.core.design import CLASSIC_CROSSTALK

    lines = ["| plant | default: 10 % band / noise per channel | best point of the --bandwidth x --proportional sweep "
             "within the noise limit and --max-bandwidth | slowest channel default / best (>= 0.8) | best point with "
             "the classic LMI's too | default / that best | the same against the isolated ones (crosstalk "
             "<= 5 %) | against the whole sweep (to 100 rad/s) | default on the front | spec (track band, detect): band "
             "/ noise | spec on the front | sweep points |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    ratios, every, unc, iso, front_d, front_cap, front_iso, front_s, errors = [], [], [], [], [], [], [], [], []

    def point(b):
        if not b:
            return "none"
        how = (f"--bandwidth {b['bandwidth']:.3g}" + (f" --proportional {b['kappa']:g}" if b["kappa"] is not None else "")
               if b["structure"] == "auto" else f"--structure classic --bandwidth {b['bandwidth']:.3g}")
        return (f"{v(b['tracking'])} / {v(b['noise'])} ({how}: {b['mode']}"
                + (f", kappa {v(b['kappa_used'])}" if b.get("kappa_used") else "") + f", crosstalk {b['crosstalk']:.2g})")

    for r in rows:
        if "error" in r:
            errors.append(r)
            lines.append(f"| {r['plant']} | {r['error'][:120]} | - | - | - | - | - | - | - | - | - | - |")
            continue
        d, b, s = r["default"], r["best"], r["spec"]
        ratios.append(r["ratio_knobs"])
        every.append(r["ratio"])
        unc.append(r["ratio_uncapped"])
        iso.append(r["ratio_isolated"])
        fd = not r["default_dominated_by"]
        front_d.append(fd)
        front_cap.append(not r["default_dominated_within_cap"])
        front_iso.append(not [p for p in r["default_dominated_within_cap"] if p["crosstalk"] <= CLASSIC_CROSSTALK])
        bk, bt = point(r["best_knobs"]), point(b)
        if s.get("ok"):
            fs = not r["spec_dominated_by"]
            front_s.append(fs)
            st = f"({s['track_band']:g}, {s['detect']:g}): {v(s['tracking'])} / {v(s['noise'])} ({s['mode']})"
            fst = "yes" if fs else f"NO ({len(r['spec_dominated_by'])} dominate)"
        else:
            st, fst = f"({s['track_band']:g}, {s['detect']:g}): {s.get('error', 'refused')[:100]}", "-"
        lines.append(f"| {r['plant']} | {v(d['tracking'])} / {v(d['noise'])} ({d['mode']}) | {bk} | "
                     f"{r['ratio_knobs']:.3f} | {bt} | {r['ratio']:.3f} | {r['ratio_isolated']:.3f} | "
                     f"{r['ratio_uncapped']:.3f} | "
                     f"{'yes' if fd else 'NO (%d dominate, %d within --max-bandwidth)' % (len(r['default_dominated_by']), len(r['default_dominated_within_cap']))} | {st} | {fst} | "
                     f"{r['sweep_points']} of {r['sweep_tried']} |")
    ok4 = bool(ratios) and min(ratios) >= 0.8
    verdict = (f"acceptance 4 {'holds' if ok4 else 'FAILS'}: the default's slowest channel tracks "
               f"{min(ratios):.3f}x to {max(ratios):.3f}x as far as the best point of the --bandwidth x --proportional "
               f"sweep within the noise limit (>= 0.8 wanted); against every point with the classic LMI's too "
               f"{min(every):.3f}x to {max(every):.3f}x ({sum(x < 0.8 for x in every)} below 0.8), against the points "
               f"that keep faults isolated, crosstalk <= 5 %, {min(iso):.3f}x to {max(iso):.3f}x; against the whole "
               f"sweep to 100 rad/s {min(unc):.3f}x to {max(unc):.3f}x; on "
               f"{len(ratios)} plants; the default is on the front on {sum(front_d)} of "
               f"{len(front_d)}, on {sum(front_cap)} within --max-bandwidth, on {sum(front_iso)} among the designs "
               f"that keep faults isolated within --max-bandwidth; the specification design on "
               f"{sum(front_s)} of {len(front_s)}"
               + (f"; {len(errors)} plants without a default design" if errors else ""))
    table = "\n".join([verdict, ""] + lines + ["", f"{elapsed:.0f} s with {a.workers} workers."])

    def plain(x):
        if isinstance(x, dict):
            return {k: plain(y) for k, y in x.items()}
        if isinstance(x, (list, tuple)):
            return [plain(y) for y in x]
        if isinstance(x, np.ndarray):
            return x.tolist()
        return x

    save("spec_front", {"rows": plain(rows), "acceptance_4": ok4, "min_ratio": min(ratios) if ratios else None,
                        "min_ratio_with_classic": min(every) if every else None, "seconds": elapsed,
                        "workers": a.workers,
                        "kappas": KAPPAS, "bands": BANDS}, table)


if __name__ == "__main__":
    main()
