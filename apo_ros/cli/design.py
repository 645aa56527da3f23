"""``design``: model file -> checks, T1/T2/S, Theorem-1 LMI with the tuning, verification -> gains file."""
from __future__ import annotations

import argparse
import shlex
import sys

from ..core.design import ApoOptions, Specification, SpecificationError, verify_printed_gains
from ..core.decoupling import compute_decoupling
from ..errors import ApoError, DesignError, ParameterError
from ..io.gains import RuntimeSettings
from ..core.model import load_model
from ..core.pipo import PipoOptions
from ..jobs.design import Calibration, run_checks_only, run_design, tradeoff_table, write_design
from ..files import check_writable, write_failed
from .common import run_main


def parser() -> argparse.ArgumentParser:
    d, dp, dc = ApoOptions(), PipoOptions(), Calibration()
    ap = argparse.ArgumentParser(prog="design", description=__doc__,
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("model", help="plant model file (YAML, docs/formats.md)")
    ap.add_argument("--checks-only", action="store_true",
                    help="run and print every check (pencil, A1-A5, ranks, invariant zeros) without the LMI; exit 0 "
                         "when all pass, else the exit code of the first failure")
    ap.add_argument("-o", "--output", help="gains file to write (ROS 2 parameters YAML); without it nothing is "
                    "written, and nothing ever is on failure")
    ap.add_argument("--observer", choices=("apo", "pipo"), default="apo", help="APO or the PI baseline")
    g = ap.add_argument_group("tuning (what the fault estimate should do; docs/tuning.md)")
    g.add_argument("--bandwidth", type=float, nargs="+", metavar="RAD_S",
                   help="-3 dB bandwidth of f_hat/f per fault channel (one value for all, or one each); "
                        "default: each channel as fast as --noise-limit allows, up to --max-bandwidth")
    g.add_argument("--max-bandwidth", type=float, default=d.max_bandwidth, help="[rad/s] the fastest a channel gets")
    g.add_argument("--noise-limit", type=float, nargs="+", metavar="RMS",
                   help=f"largest fault-free f_hat RMS (input units) at sensor noise --noise-std: one value for every "
                        f"fault channel, or one per channel (default {d.noise_limit:g}; not with a specification, which "
                        "takes the least noise that meets it)")
    g.add_argument("--noise-std", type=float, nargs="+", default=[dc.noise_std], metavar="STD",
                   help="std of the white sensor noise (output units), one value for every output or one per output: "
                        "the noise the limit is stated at, and the noise of the --calibrate run (unless its scenario "
                        "states its own)")
    g.add_argument("--rate", type=float, default=d.rate,
                   help="[Hz] the sample rate the observer runs at: the discrete observer is verified there (stability, "
                        "the lowest rate it holds from) and the noise, bandwidth and crosstalk figures are stated there")
    g.add_argument("--damping", type=float, default=d.damping, help="damping zeta of the per-channel fault loop")
    g.add_argument("--proportional", type=float,
                   help="kappa = share of the proportional term (0 < kappa < 2 zeta); default: chosen per channel "
                        "from 0.03, 0.1, 0.35, 1.1 for the best tracking at the noise limit")
    g.add_argument("--structure", choices=("auto", "decoupled", "classic"), default=d.structure,
                   help="decoupled: fault directions as eigenvectors of N_i and F^T Q F diagonal, so channels never "
                        "couple; classic: the paper's LMI with Gamma fitted; auto: decoupled where it applies")
    sp = ap.add_argument_group("specification (what the user needs, per fault channel: one value for all or one "
                               "each; the tuning then meets it with the least noise, or exits 4 saying what is "
                               "achievable; docs/tuning.md#designing-from-a-specification)")
    sp.add_argument("--track-band", type=float, nargs="+", metavar="RAD_S",
                    help="f_hat follows f within 10 %% up to this frequency, at --rate")
    sp.add_argument("--detect", type=float, nargs="+", metavar="SIZE",
                    help="the smallest constant fault (input units) that must be flagged: within --detect-within "
                         "with probability 0.9, at --false-alarm-rate and --noise-std")
    sp.add_argument("--false-alarm-rate", type=float, nargs="+", metavar="PER_HOUR", default=[1.0],
                    help="false alarms per hour the thresholds are set for, from the noise statistics of the "
                         "evaluator's signal (also without --track-band/--detect)")
    sp.add_argument("--detect-within", type=float, default=Specification().window, metavar="SECONDS",
                    help="the time within which a fault of the --detect size must be flagged")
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
    lm.add_argument("--decay", type=float, default=d.decay,
                    help="[1/s] the state error decays at least this fast (Re eig(N_i) < -decay); raised by itself "
                         "when the design is not stable at --rate")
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
    gc = ap.add_argument_group("detection thresholds (always written: for --false-alarm-rate, docs/tuning.md)")
    gc.add_argument("--calibrate", action="store_true",
                    help="cross-check the thresholds (from the noise statistics, for --false-alarm-rate) with a "
                         "fault-free simulated run (noise --noise-std)")
    gc.add_argument("--calibration-scenario",
                    help="scenario file for it (default: the paper scenario for the circuit, else the generic one)")
    gc.add_argument("--calibration-duration", type=float, default=dc.duration, help="[s] length of that run")
    gc.add_argument("--threshold-floor", type=float, default=dc.floor,
                    help="[input units] no threshold below this: the smallest fault worth a flag")
    ap.add_argument("--discretization", choices=("vertex", "exact"), default="vertex",
                    help="observer discretisation written into the file")
    return ap


def _positive(values, what: str) -> None:
    if not all(v == v and 0 < v < float("inf") for v in values):
        raise ParameterError(f"needs positive numbers, got {values}", what)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    _positive(args.noise_std, "--noise-std")
    _positive([args.rate], "--rate")
    spec = Specification(tuple(args.track_band) if args.track_band else None, tuple(args.detect) if args.detect else None,
                         tuple(args.false_alarm_rate), args.detect_within, args.threshold_floor)
    if spec.designs and args.noise_limit is not None:
        raise ParameterError("a specification (--track-band, --detect) takes the least noise that meets it; "
                             "--noise-limit is for the default tuning", "--noise-limit")
    if spec.designs and args.observer != "apo":
        raise ParameterError("a specification designs the APO's loops (--observer apo)",
                             "--track-band" if spec.track_band else "--detect")
    args.noise_limit = args.noise_limit or [ApoOptions().noise_limit]
    _positive(args.noise_limit, "--noise-limit")
    if not (args.threshold_floor == args.threshold_floor and args.threshold_floor >= 0):
        raise ParameterError(f"must be >= 0, got {args.threshold_floor}", "--threshold-floor")
    if args.checks_only:
        _, text, rep = run_checks_only(args.model, args.t1)
        print(text)
        rep.raise_if_failed()
        print("every check passed")
        return 0
    if args.check_paper_gains:
        from ..sim import paper

        model = load_model(args.model)
        dec = compute_decoupling(model, args.t1)
        ver = verify_printed_gains(model, dec, paper.K, paper.U)
        print(f"paper's printed K_i and U with T1 ({args.t1}):")
        print(ver.text())
        ver.raise_if_failed("paper's printed gains")
        return 0
    noise_std = args.noise_std[0] if len(args.noise_std) == 1 else tuple(args.noise_std)
    apo = ApoOptions(bandwidth=tuple(args.bandwidth) if args.bandwidth else None, max_bandwidth=args.max_bandwidth,
                     noise_limit=args.noise_limit[0] if len(args.noise_limit) == 1 else tuple(args.noise_limit),
                     sensor_noise=noise_std, rate=args.rate, damping=args.damping, discretization=args.discretization,
                     decay=args.decay,
                     proportional=args.proportional, structure=args.structure,
                     sigma=args.sigma, gamma=tuple(args.gamma) if args.gamma else None, gain_scale=args.gain_scale,
                     mu=args.mu, margin=args.margin, p_min=args.p_min, equalities=args.equalities,
                     t1_method=args.t1, solver=args.solver, formulation=args.formulation, spec=spec)
    pipo = PipoOptions(decay_rate=args.decay_rate, t1_method=args.t1, solver=args.solver, rate=args.rate,
                       discretization=args.discretization)
    cal = (Calibration(args.calibration_scenario, noise_std, args.calibration_duration, floor=args.threshold_floor)
           if args.calibrate else None)
    command = "design " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    if args.output:  # before any work: a design can take minutes
        check_writable(args.output, "--output")
    if args.tradeoff_plot:
        check_writable(args.tradeoff_plot, "--tradeoff-plot")
    try:
        run = run_design(args.model, args.observer, apo, pipo, cal, RuntimeSettings(args.discretization),
                         command=command, omega=args.omega, notify=lambda text: print(text, file=sys.stderr),
                         threshold_floor=args.threshold_floor)
    except ApoError as exc:  # every check is printed every time: also those before the failure
        checks, ver = getattr(exc, "checks", None), getattr(exc, "verification", None)
        if checks is not None:
            print("checks:\n" + checks.text())
        if ver is not None and ver.items:
            print("verification (independent of the solver):\n" + ver.text())
        if getattr(exc, "details", ""):  # an unmet specification's figures are the error's message: with it
            print(exc.details, file=sys.stderr if isinstance(exc, SpecificationError) else sys.stdout)
        if isinstance(exc, DesignError):  # a bad file or an unmet assumption: the error line says it all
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
