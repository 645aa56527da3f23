"""``report``: a bag's Figures 2-5 as PNG and, where the true f is in the bag, the metrics table."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.bag import BagReader
from ..io.cdr import CdrError, decode_joint_state
from ..errors import BagError
from ..sim.metrics import RunMetrics, compute_metrics, fault_windows_from_truth, metrics_table, seconds_from_start
from ..sim.simulation import channel_names
from ..sim.plots import paper_figures


@dataclass
class Report:
    files: list[Path]
    metrics: dict[str, RunMetrics]
    table: str
    damage: str


def _series(reader: BagReader, topics: list[str]) -> dict[str, dict[int, np.ndarray]]:
    out: dict[str, dict[int, np.ndarray]] = {t: {} for t in topics}
    labels: dict[str, list[str]] = {}
    for m in reader.messages(topics):
        try:
            stamp, values, names = decode_joint_state(m.data)
        except CdrError:
            continue
        out[m.topic][stamp] = values
        labels.setdefault(m.topic, names)
    return out, labels


def _diagnostic_flags(reader: BagReader, namespace: str, inputs: list[str], t_ns: np.ndarray) -> np.ndarray | None:
    """Fault flags from the recorded /diagnostics of this namespace's observer, if any."""
    if "/diagnostics" not in reader.topics:
        return None
    try:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message
    except ImportError:
        return None
    recs = []
    for m in reader.messages(["/diagnostics"]):
        try:
            arr = deserialize_message(m.data, DiagnosticArray)
        except Exception:  # a damaged message: skip it
            continue
        for st in arr.status:
            if st.name.endswith(f": {namespace or '/'}"):
                stamp = arr.header.stamp.sec * 1_000_000_000 + arr.header.stamp.nanosec
                recs.append((stamp, {kv.key: kv.value for kv in st.values}))
    if not recs:
        return None
    recs.sort(key=lambda r: r[0])
    stamps = np.array([r[0] for r in recs])
    idx = np.searchsorted(stamps, t_ns, side="right") - 1
    flags = np.zeros((len(t_ns), len(inputs)), dtype=bool)
    for j, lab in enumerate(inputs):
        vals = np.array([r[1].get(f"fault.{lab}") == "true" for r in recs])
        ok = idx >= 0
        flags[ok, j] = vals[idx[ok]]
    return flags


def make_report(bag: str | Path, out_dir: str | Path, namespaces: list[str] | None = None) -> Report:
    """Figures 2-5 (PNG, one column per observer namespace) and, where the true f was recorded,
    the metrics table, from a bag with f_hat and residual topics. Returns a Report (files,
    metrics per namespace, table text, damage found)."""
    reader = BagReader(bag)
    found = sorted({t.rsplit("/", 1)[0] for t in reader.topics if t.endswith("/f_hat")})
    namespaces = [n.rstrip("/") for n in namespaces] if namespaces else found
    if not namespaces:
        raise BagError("no */f_hat topic: nothing to report (run `offline` on it first?)", str(bag))
    runs, mets = {}, {}
    t_ref = f_true = None
    windows = []
    for ns in namespaces:
        topics = [f"{ns}/{t}" for t in ("f_hat", "residual", "f", "x", "x_hat")]
        missing = [t for t in topics[:2] if t not in reader.topics]
        if missing:
            raise BagError(f"missing topic {missing[0]}", str(bag))
        series, labels = _series(reader, [t for t in topics if t in reader.topics])
        keys = set(series[f"{ns}/f_hat"]) & set(series[f"{ns}/residual"])
        has_f = f"{ns}/f" in reader.topics and series[f"{ns}/f"]
        if has_f:
            keys &= set(series[f"{ns}/f"])
        t_ns = np.array(sorted(keys), dtype=np.int64)
        if not t_ns.size:
            raise BagError(f"{ns}: no stamps shared by f_hat and residual", str(bag))
        get = lambda name: np.array([series[f"{ns}/{name}"][k] for k in t_ns])  # noqa: E731
        f_hat, r = get("f_hat"), get("residual")
        inputs = labels.get(f"{ns}/f_hat") or [f"u{j + 1}" for j in range(f_hat.shape[1])]
        flags = _diagnostic_flags(reader, ns, inputs, t_ns)
        t = seconds_from_start(t_ns)
        runs[ns or "/"] = {"r": r, "f_hat": f_hat, "flags": flags}
        if t_ref is None:
            t_ref = t
        if has_f:
            f = get("f")
            if f_true is None:
                f_true = f
            windows = fault_windows_from_truth(t, f)
            xs = [get(n) if all(k in series.get(f"{ns}/{n}", {}) for k in t_ns) else None for n in ("x", "x_hat")]
            mets[ns or "/"] = compute_metrics(t, f, f_hat, windows, flags, xs[0], xs[1], r,
                                              channel_names(inputs))
    # one time axis for the figures: the first namespace's (all must share it to sit side by side)
    lengths = {len(v["f_hat"]) for v in runs.values()}
    if len(lengths) > 1:
        n = min(lengths)
        runs = {k: {kk: (vv[:n] if vv is not None else None) for kk, vv in v.items()} for k, v in runs.items()}
        t_ref = t_ref[:n]
        f_true = f_true[:n] if f_true is not None else None
    files = paper_figures(out_dir, t_ref, runs, f_true, windows, title=Path(bag).name)
    table = metrics_table(mets) if mets else "(no true f in the bag: no metrics)"
    return Report(files, mets, table, reader.damage)
