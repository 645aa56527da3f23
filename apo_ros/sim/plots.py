"""The paper's Figures 2-5 as PNG, observers side by side (matplotlib, Agg backend).

Fig. 2: residual r1, Fig. 3: residual r2, Fig. 4: f1 and f_hat1, Fig. 5: f2 and f_hat2. Shaded
bands are the true fault windows; the red ticks at the bottom of Figs. 4-5 mark where the
evaluator flags that actuator.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(plt, fig, path: Path) -> None:
    """The figure as PNG, atomically (a temporary name, then renamed; removed on failure)."""
    tmp = path.with_suffix(".tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)


def paper_figures(out_dir: str | Path, t: np.ndarray, runs: dict[str, dict], f_true: np.ndarray | None,
                  windows: list[tuple[int, float, float]], title: str = "", channels: list[str] | None = None) -> list[Path]:
    """``runs``: name -> {"r": (N, m), "f_hat": (N, p_f), "flags": (N, p_f) or None}; ``channels``
    the fault channels' names. Figures 2-3 show r1, r2, Figures 4.. one per fault channel.
    Returns the files."""
    plt = _mpl()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(runs)
    files = []
    p = next(iter(runs.values()))["f_hat"].shape[1]
    m = next(iter(runs.values()))["r"].shape[1]
    specs = []
    for k in range(min(2, m)):
        specs.append((f"fig{2 + k}_residual_r{k + 1}.png", f"Fig. {2 + k}: residual r{k + 1}(t)", "r", k))
    for j in range(p):  # one figure per fault channel (the paper has two)
        name = f" ({channels[j]})" if channels and j < len(channels) else ""
        specs.append((f"fig{4 + j}_fault_f{j + 1}.png", f"Fig. {4 + j}: fault f{j + 1}{name}(t) and its estimate", "f", j))
    for fname, ftitle, what, idx in specs:
        fig, axes = plt.subplots(1, len(names), figsize=(6.2 * len(names), 3.6), sharey=True, squeeze=False)
        for ax, name in zip(axes[0], names):
            run = runs[name]
            for j, a, b in windows:
                ax.axvspan(a, b, color="0.9" if j != idx or what == "r" else "#ffe9c9", zorder=0)
            if what == "r":
                ax.plot(t, run["r"][:, idx], lw=0.8, color="C0", label=f"r{idx + 1}")
                ax.set_ylabel(f"r{idx + 1}")
            else:
                if f_true is not None:
                    ax.plot(t, f_true[:, idx], lw=1.4, color="k", label=f"f{idx + 1} (true)")
                ax.plot(t, run["f_hat"][:, idx], lw=0.9, color="C1", label=f"f_hat{idx + 1}")
                flags = run.get("flags")
                if flags is not None and flags[:, idx].any():
                    lo = ax.get_ylim()[0]
                    ax.fill_between(t, lo, lo + 0.04 * (ax.get_ylim()[1] - lo), where=flags[:, idx], color="C3",
                                    step="post", label="flagged", lw=0)
                ax.set_ylabel(f"f{idx + 1}")
            ax.set_title(f"{name}")
            ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        fig.suptitle(f"{ftitle}{' - ' + title if title else ''}")
        fig.tight_layout()
        path = out / fname
        save_figure(plt, fig, path)
        files.append(path)
    return files


def tradeoff_figure(path: str | Path, faults, points, noise_std, title: str = "") -> Path:
    """Bandwidth against fault-free f̂ noise, one line per fault channel; ``points`` are
    (bandwidth (p_f,), noise (p_f,), is_the_design)."""
    plt = _mpl()
    path = Path(path)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for j, lab in enumerate(faults):
        pts = sorted((float(b[j]), float(n[j])) for b, n, _ in points)
        ax.loglog([p[1] for p in pts], [p[0] for p in pts], "o-", ms=3, lw=1, color=f"C{j}", label=lab)
        for b, n, chosen in points:
            if chosen:
                ax.loglog([n[j]], [b[j]], "*", ms=12, color=f"C{j}")
    ax.set_xlabel(f"fault-free f_hat RMS at sensor noise std {noise_std}")
    ax.set_ylabel("f_hat/f bandwidth (-3 dB) [rad/s]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, title="fault channel (* = design)")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(plt, fig, path)
    return path
