"""``design``: model file -> checks, T1/T2/S, Theorem-1 LMI with the tuning, verification -> gains file."""
from __future__ import annotations

import argparse
import shlex
import sys

from ..core.design import ApoOptions, verify_printed_gains
from ..core.decoupling import compute_decoupling
from ..errors import DesignError
from ..io.gains import RuntimeSettings
from ..core.model import load_model
from ..core.pipo import PipoOptions
from ..jobs.design import Calibration, run_design, tradeoff_table, write_design
from ..io.files import check_writable, write_failed
from .common import run_main


def parser() -> argparse.ArgumentParser:
    d, dp, dc = ApoOptions(), PipoOptions(), Calibration()
    ap = argparse.ArgumentParser(prog="design", description=__doc__,
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("model", help="plant model file (YAML, docs/formats.md)")
    ap.add_argument("-o", "--output", help="gains file to write (ROS 2 parameters YAML); without it nothing is "
                    "written, and nothing ever is on failure")
    ap.add_argument("--observer", choices=("apo", "pipo"), default="apo", help="APO or the PI baseline")
    g = ap.add_argument_group("tuning (what the fault estimate should do; docs/tuning.md)")
    g.add_argument("--bandwidth", type=float, nargs="+", metavar="RAD_S",
                   help="-3 dB bandwidth of f_hat/f per fault channel (one value for all, or one each); "
                        "default: each channel as fast as --noise-limit allows, up to --max-bandwidth")
    g.add_argument("--max-bandwidth", type=float, default=d.max_bandwidth, help="[rad/s] the fastest a channel gets")
    g.add_argument("--noise-limit", type=float, default=d.noise_limit,
                   help="largest fault-free f_hat RMS per channel (input units) at sensor noise --noise-std")
    g.add_argument("--noise-std", type=float, default=dc.noise_std,
                   help="std of the white sensor noise on every output (output units): the noise the limit is "
                        "stated at, and the noise of the --calibrate run")
    g.add_argument("--rate", type=float, default=d.rate, help="[Hz] the sample rate the observer runs at (noise figures)")
    g.add_argument("--damping", type=float, default=d.damping, help="damping zeta of the per-channel fault loop")
    g.add_argument("--proportional", type=float,
                   help="kappa = share of the proportional term (0 < kappa < 2 zeta); default: chosen per channel "
                        "from 0.03, 0.1, 0.35, 1.1 for the best tracking at the noise limit")
    g.add_argument("--structure", choices=("auto", "decoupled", "classic"), default=d.structure,
                   help="decoupled: fault directions as eigenvectors of N_i and F^T Q F diagonal, so channels never "
                        "couple; classic: the paper's LMI with Gamma fitted; auto: decoupled where it applies")
    g.add_argument("--tradeoff", action="store_true",
                   help="also print the bandwidth-noise curve of this plant (one LMI per point)")
    g.add_argument("--tradeoff-plot", metavar="PNG", help="and draw it into this file")
    g.add_argument("--omega", type=float, default=2.5, help="[rad/s] frequency at which to report f_hat/f")
    r = ap.add_argument_group("raw knobs (experts: any of them switches the tuning off)")
    r.add_argument("--sigma", type=float, help="sigma of (9)/(50) (raw default 50)")
    r.add_argument("--gain-scale", type=float, help="Gamma = gain_scale * diag(gamma) (raw default 10)")
    r.add_argument("--gamma", type=float, nargs="+", help="diagonal of Gamma0, one per fault channel (raw default ones)")
    lm = ap.add_argument_group("the LMI")
    lm.add_argument("--mu", type=float, default=d.mu, help="mu of Lemma 1")
    lm.add_argument("--margin", type=float, default=d.margin, help="Xi_i (balanced by diag(I, sqrt(sigma))) <= -margin I")
    lm.add_argument("--p-min", type=float, default=d.p_min, help="P1 = P2 = P3 = p_min I")
    lm.add_argument("--equalities", choices=("exact", "relaxed"), default=d.equalities,
                    help="(34)-(35) exactly, or the corrected eta-relaxation of Remark 1")
    lm.add_argument("--t1", choices=("fault-preserving", "pinv"), default=d.t1_method,
                    help="T1 with T1 F = F, or the paper's pseudo-inverse (28), which is fault-blind on the circuit")
    lm.add_argument("--solver", default=d.solver, help="cvxpy solver")
    lm.add_argument("--formulation", choices=("joint", "eliminated"), default=d.formulation,
                    help="joint LMI in (Q, W~_i), or W~_i eliminated by the projection lemma (faster for large "
                         "models; uses the classic structure)")
    lm.add_argument("--check-paper-gains", action="store_true",
                    help="verify the paper's printed K_i and U instead of designing (they fail)")
    gp = ap.add_argument_group("PIPO")
    gp.add_argument("--decay-rate", type=float, default=dp.decay_rate, help="decay rate alpha [1/s]")
    gc = ap.add_argument_group("detection thresholds")
    gc.add_argument("--calibrate", action="store_true",
                    help="derive thresholds from a fault-free simulated run (noise --noise-std)")
    gc.add_argument("--calibration-scenario",
                    help="scenario file for it (default: the paper scenario for the circuit, else the generic one)")
    gc.add_argument("--calibration-duration", type=float, default=dc.duration, help="[s] length of that run")
    ap.add_argument("--discretization", choices=("vertex", "exact"), default="vertex",
                    help="observer discretisation written into the file")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.check_paper_gains:
        from ..sim import paper

        model = load_model(args.model)
        dec = compute_decoupling(model, args.t1)
        ver = verify_printed_gains(model, dec, paper.K, paper.U)
        print(f"paper's printed K_i and U with T1 ({args.t1}):")
        print(ver.text())
        ver.raise_if_failed("paper's printed gains")
        return 0
    apo = ApoOptions(bandwidth=tuple(args.bandwidth) if args.bandwidth else None, max_bandwidth=args.max_bandwidth,
                     noise_limit=args.noise_limit, sensor_noise=args.noise_std, rate=args.rate, damping=args.damping,
                     proportional=args.proportional, structure=args.structure,
                     sigma=args.sigma, gamma=tuple(args.gamma) if args.gamma else None, gain_scale=args.gain_scale,
                     mu=args.mu, margin=args.margin, p_min=args.p_min, equalities=args.equalities,
                     t1_method=args.t1, solver=args.solver, formulation=args.formulation)
    pipo = PipoOptions(decay_rate=args.decay_rate, t1_method=args.t1, solver=args.solver, rate=args.rate)
    cal = Calibration(args.calibration_scenario, args.noise_std, args.calibration_duration) if args.calibrate else None
    command = "design " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    if args.output:  # before any work: a design can take minutes
        check_writable(args.output, "--output")
    if args.tradeoff_plot:
        check_writable(args.tradeoff_plot, "--tradeoff-plot")
    try:
        run = run_design(args.model, args.observer, apo, pipo, cal, RuntimeSettings(args.discretization),
                         command=command, omega=args.omega, notify=lambda text: print(text, file=sys.stderr))
    except DesignError:
        print("no gains file written", file=sys.stderr)
        raise
    print(run.report)
    if args.tradeoff or args.tradeoff_plot:
        print("bandwidth-noise trade-off (this plant, this loop shape; one LMI per point):")
        print(tradeoff_table(run, apo, args.tradeoff_plot))
    if args.output:
        try:
            write_design(run, args.output)
        except OSError as exc:  # e.g. the disk filled up while we designed: nothing half-written is left
            raise write_failed(exc, args.output, "--output") from None
        print(f"wrote {args.output}")
    else:
        print("nothing written (no -o/--output given)", file=sys.stderr)
    return 0


def entry() -> int:
    return run_main(main)


if __name__ == "__main__":
    sys.exit(entry())
