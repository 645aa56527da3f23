"""Design the APO for the paper's circuit, simulate a fault and plot f_hat against f - with the
public API only (``import apo_ros``).

    .venv/bin/python examples/design_and_simulate.py [--out out/example.png]
"""
import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import apo_ros  # noqa: E402

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=str(HERE.parent / "config" / "circuit.yaml"))
    ap.add_argument("--out", default="out/example.png")
    args = ap.parse_args()

    model = apo_ros.load_model(args.model)
    print(apo_ros.run_checks(model).text())
    design = apo_ros.design_apo(model)  # the default tuning: as fast as the noise limit allows
    design.verification.raise_if_failed()
    for label, bw in zip(model.labels.faults, design.tuning.bandwidth):
        print(f"f_hat/f bandwidth for {label}: {bw:.1f} rad/s")

    scenario = apo_ros.load_scenario(None, model).with_(noise_std=0.01, duration=32.0)
    result = apo_ros.simulate(model, scenario, {"APO": (design.gains, None)})
    run = result.runs["APO"]
    for fm in run.metrics.faults:
        print(f"{fm.label}: RMSE {fm.rmse:.3f} of RMS {fm.f_rms:.3f}, detected after "
              f"{fm.detection_delay * 1e3:.0f} ms" if fm.detection_delay is not None else f"{fm.label}: missed")

    t = result.record.t
    fig, axes = plt.subplots(model.pf, 1, figsize=(7, 2.4 * model.pf), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, result.record.f[:, j], "k", lw=1.4, label="f (true)")
        ax.plot(t, run.f_hat[:, j], color="C1", lw=0.8, label="f_hat")
        ax.set_ylabel(model.labels.faults[j])
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
