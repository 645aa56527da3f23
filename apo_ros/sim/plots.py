"""The paper's Figures 2-5 as PNG, observers side by side (matplotlib, Agg backend).

Fig. 2: residual r1, Fig. 3: residual r2 (and one figure more per further residual that is not
identically zero: fig3_residual_r3.png, ...; a residual that is zero throughout, as S can make
one, is left out), Fig. 4: f1 and f_hat1, Fig. 5: f2 and f_hat2, one per fault channel. Axes
carry the units of the model's labels where it gives them (labels.units). Shaded bands are the
true fault windows; the red band at the bottom of the fault figures marks where the evaluator
flags that actuator (at least 2 px wide wherever a flag is up, however short).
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
                  windows: list[tuple[int, float, float]], title: str = "", channels: list[str] | None = None,
                  outputs: list[str] | None = None, units: dict | None = None) -> list[Path]:
    """``runs``: name -> {"r": (N, m), "f_hat": (N, p_f), "flags": (N, p_f) or None}; ``channels``
    the fault channels' names, ``outputs`` the outputs' (residual r_k is in output k's units),
    ``units`` label -> unit text. Figures 2, 3, ... show every residual that is not zero
    throughout, Figures 4.. one per fault channel. Returns the files."""
    plt = _mpl()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(runs)
    files = []
    p = next(iter(runs.values()))["f_hat"].shape[1]
    m = next(iter(runs.values()))["r"].shape[1]
    units = units or {}

    def unit(label) -> str:
        return f" [{units[label]}]" if label is not None and label in units else ""

    peak = max(float(np.nanmax(np.abs(run["r"]))) if run["r"].size else 0.0 for run in runs.values())
    live = [k for k in range(m)
            if any(run["r"].size and float(np.nanmax(np.abs(run["r"][:, k]))) > 1e-12 * max(peak, 1e-300)
                   for run in runs.values())] or list(range(min(1, m)))
    specs = []
    for n_fig, k in enumerate(live):
        fig_no = 2 if n_fig == 0 else 3
        specs.append((f"fig{fig_no}_residual_r{k + 1}.png", f"Fig. {fig_no}: residual r{k + 1}(t)", "r", k))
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
                ax.set_ylabel(f"r{idx + 1}" + unit(outputs[idx] if outputs and idx < len(outputs) else None))
            else:
                if f_true is not None:
                    ax.plot(t, f_true[:, idx], lw=1.4, color="k", label=f"f{idx + 1} (true)")
                ax.plot(t, run["f_hat"][:, idx], lw=0.9, color="C1", label=f"f_hat{idx + 1}")
                flags = run.get("flags")
                if flags is not None and flags[:, idx].any():
                    lo, hi = ax.get_ylim()
                    for a, b in _stretches(t, flags[:, idx]):  # spans, not per-sample slivers: visible at any rate
                        ax.axvspan(a, b, ymin=0.0, ymax=0.05, color="C3", lw=1.5, zorder=3)
                    ax.plot([], [], color="C3", lw=6, label="flagged")
                    ax.set_ylim(lo, hi)
                ax.set_ylabel(f"f{idx + 1}" + unit(channels[idx] if channels and idx < len(channels) else None))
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


def _stretches(t: np.ndarray, up: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) [s] of each run of True in ``up`` (a flag held until the next sample)."""
    up = np.asarray(up, bool)
    if not up.any():
        return []
    d = np.diff(np.concatenate([[0], up.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return [(float(t[a]), float(t[min(b, len(t) - 1)]) + (dt if b >= len(t) else 0.0)) for a, b in zip(starts, ends)]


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
