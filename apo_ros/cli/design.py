"""``design``: model file -> checks, T1/T2/S, Theorem-1 LMI, verification -> gains file."""
from __future__ import annotations

import argparse
import shlex
import sys

from ..design import ApoOptions, verify_printed_gains
from ..decoupling import compute_decoupling
from ..errors import DesignError
from ..gains import RuntimeSettings
from ..model import load_model
from ..pipo import PipoOptions
from ..workflow import Calibration, run_design, write_design
from .common import run_main


def parser() -> argparse.ArgumentParser:
    d, dp = ApoOptions(), PipoOptions()
    ap = argparse.ArgumentParser(prog="design", description=__doc__)
    ap.add_argument("model", help="plant model file (YAML, see README)")
    ap.add_argument("-o", "--output", help="gains file to write (ROS 2 parameters YAML); nothing is written on failure")
    ap.add_argument("--observer", choices=("apo", "pipo"), default="apo", help="APO (default) or the PI baseline")
    g = ap.add_argument_group("APO (Theorem 1)")
    g.add_argument("--sigma", type=float, default=d.sigma, help=f"sigma of (9)/(50) (default {d.sigma:g})")
    g.add_argument("--mu", type=float, default=d.mu, help=f"mu of Lemma 1 (default {d.mu:g})")
    g.add_argument("--gamma", type=float, nargs="+", help="diagonal of the base learning rate Gamma0 (default ones)")
    g.add_argument("--gain-scale", type=float, default=d.gain_scale,
                   help=f"Gamma = gain_scale * Gamma0: the fault-estimation speed knob (default {d.gain_scale:g})")
    g.add_argument("--margin", type=float, default=d.margin, help=f"Xi_i <= -margin I (default {d.margin:g})")
    g.add_argument("--p-min", type=float, default=d.p_min, help=f"P1 = P2 = P3 = p_min I (default {d.p_min:g})")
    g.add_argument("--equalities", choices=("exact", "relaxed"), default=d.equalities,
                   help="(34)-(35) exactly, or the corrected eta-relaxation of Remark 1")
    g.add_argument("--t1", choices=("fault-preserving", "pinv"), default=d.t1_method,
                   help="T1 with T1 F = F (default) or the paper's pseudo-inverse (28), which is fault-blind here")
    g.add_argument("--solver", default=d.solver, help="cvxpy solver (default CLARABEL)")
    g.add_argument("--formulation", choices=("joint", "eliminated"), default=d.formulation,
                   help="joint LMI in (Q, W~_i) (default), or W~_i eliminated by the projection lemma: LMIs in Q "
                        "alone, then W~_i per vertex - much faster for large models")
    g.add_argument("--check-paper-gains", action="store_true",
                   help="verify the paper's printed K_i and U instead of designing (they fail)")
    gp = ap.add_argument_group("PIPO")
    gp.add_argument("--decay-rate", type=float, default=dp.decay_rate, help=f"decay rate alpha (default {dp.decay_rate:g} 1/s)")
    gc = ap.add_argument_group("detection thresholds")
    gc.add_argument("--calibrate", action="store_true", help="derive thresholds from a fault-free simulated run")
    gc.add_argument("--calibration-scenario", help="scenario file for it (default: the paper scenario)")
    gc.add_argument("--noise-std", type=float, default=0.01, help="sensor noise std of that run (default 0.01)")
    gc.add_argument("--calibration-duration", type=float, default=40.0)
    ap.add_argument("--discretization", choices=("vertex", "exact"), default="vertex",
                    help="observer discretisation written into the file (default vertex)")
    ap.add_argument("--omega", type=float, default=2.5, help="frequency [rad/s] at which to report f_hat/f")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.check_paper_gains:
        from .. import paper

        model = load_model(args.model)
        dec = compute_decoupling(model, args.t1)
        ver = verify_printed_gains(model, dec, paper.K, paper.U)
        print(f"paper's printed K_i and U with T1 ({args.t1}):")
        print(ver.text())
        ver.raise_if_failed("paper's printed gains")
        return 0
    apo = ApoOptions(sigma=args.sigma, mu=args.mu, gamma=tuple(args.gamma) if args.gamma else None,
                     gain_scale=args.gain_scale, margin=args.margin, p_min=args.p_min, equalities=args.equalities,
                     t1_method=args.t1, solver=args.solver, formulation=args.formulation)
    pipo = PipoOptions(decay_rate=args.decay_rate, t1_method=args.t1, solver=args.solver)
    cal = Calibration(args.calibration_scenario, args.noise_std, args.calibration_duration) if args.calibrate else None
    command = "design " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    try:
        run = run_design(args.model, args.observer, apo, pipo, cal, RuntimeSettings(args.discretization),
                         command=command, omega=args.omega)
    except DesignError:
        print("no gains file written", file=sys.stderr)
        raise
    print(run.report)
    if args.output:
        write_design(run, args.output)
        print(f"wrote {args.output}")
    return 0


def entry() -> int:
    return run_main(main)


if __name__ == "__main__":
    sys.exit(entry())
