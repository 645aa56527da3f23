"""``batch``: every bag of a fleet through the offline pipeline, one table back (no ROS).

Each bag (a rosbag2 folder) is one task (jobs/engine.py: Ray or plain processes). A task runs
``run_offline`` on every namespace with u, y, θ (outputs-only, into a temporary bag, or kept
with ``outputs``), reads the estimates back, and computes, where the true f was recorded, the
same metrics as ``report`` (``compute_metrics`` over the windows ``fault_windows_from_truth``
finds), with the fault flags of the ``fault_state`` topic. One row per bag and namespace
(``COLUMNS``); a bag that cannot be read gets one row with its error, and the rest go on.

The results folder holds ``bags.parquet`` and ``bags.csv`` (same rows, written atomically). A
new run into the same folder keeps the rows of bags whose path and content hash (sha256 over
the folder's files) are unchanged, and runs only the others, unless ``force``.
"""
from __future__ import annotations

import glob
import hashlib
import io
import json
import math
import os
import shutil
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ApoError, ParameterError
from .engine import EngineInfo, TaskFailure, run_tasks

RESULTS_PARQUET = "bags.parquet"
RESULTS_CSV = "bags.csv"

# (name, pyarrow type, meaning): the table's columns, in order (docs/fleet.md shows this list)
COLUMNS = [
    ("bag", "string", "the bag folder (absolute path)"),
    ("namespace", "string", "whose u, y, theta (empty when the bag could not be read)"),
    ("content_hash", "string", "sha256 over the bag folder's file names and bytes"),
    ("status", "string", "ok; error (the bag is unreadable or unusable: see error); failed (the worker died: retried next run)"),
    ("error", "string", "what was wrong (empty when ok)"),
    ("samples", "int64", "samples estimated"),
    ("messages", "int64", "input messages read"),
    ("duration_s", "float64", "[s] first to last estimated sample"),
    ("rejected", "int64", "messages the pipeline's checks rejected"),
    ("missing", "int64", "samples with a missing u, y or theta"),
    ("gaps", "int64", "gaps in the stamps"),
    ("resets", "int64", "observer restarts after a gap longer than reset_after"),
    ("clipped", "int64", "samples with theta clipped into its box"),
    ("damage", "string", "what was damaged in the bag and skipped (empty: none)"),
    ("lost", "int64", "messages lost to the damage"),
    ("flagged_episodes", "int64", "stretches with a fault flag up, over all fault channels"),
    ("flagged", "string", "those stretches: 'channel start_s+duration_s', first 20"),
    ("has_truth", "bool_", "the true f was recorded (the metrics below need it)"),
    ("fault_windows", "int64", "fault windows in the true f"),
    ("detected", "int64", "fault windows with a flag on their channel"),
    ("rmse_mean", "float64", "mean over the windows of the f_hat RMSE after 1 s [input units]"),
    ("rmse_max", "float64", "largest of them"),
    ("delay_mean_s", "float64", "[s] mean detection delay over the detected windows"),
    ("delay_max_s", "float64", "[s] largest detection delay"),
    ("false_alarms", "int64", "flags rising while no fault is active, all channels"),
    ("isolation_errors", "int64", "flags rising on a channel while only another one is faulty"),
    ("fault_free_rms_max", "float64", "largest f_hat RMS over the fault-free stretches, over channels"),
    ("metrics_json", "string", "every number of compute_metrics for this bag and namespace, as JSON"),
    ("seconds", "float64", "[s] the task's wall time"),
    ("worker", "string", "host:pid that ran it"),
]


@dataclass
class BagTask:
    """One bag for a worker: everything it needs travels with it (the gains as text)."""

    bag: str
    content_hash: str
    gains_text: str
    namespace: str | None = None
    outputs: str | None = None  # folder to keep the output bags in (None: a temporary one)
    error: str = ""  # set by the driver when the path is no bag at all: the worker only reports it


@dataclass
class BatchResult:
    """What ``run_batch`` did: ``rows`` (every row of the results, old and new), ``ran``
    (bags processed now), ``skipped`` (bags whose rows were kept), ``errors`` (rows with status
    other than ok among the new ones), the files written, how it ran and its wall time [s]."""

    rows: list[dict]
    ran: int
    skipped: int
    errors: int
    parquet: Path
    csv: Path
    engine: EngineInfo | None
    seconds: float
    new_rows: list[dict] = field(default_factory=list)


# -- finding the bags -----------------------------------------------------------------------------
def _is_bag(p: Path) -> bool:
    return p.is_dir() and ((p / "metadata.yaml").is_file() or any(p.glob("*.mcap")))


def find_bags(paths: list[str]) -> list[tuple[str, str]]:
    """(bag folder, error) for every bag under ``paths``: a bag folder itself, a folder searched
    for bag folders (not inside a bag), or a glob. A path given that matches nothing, or a
    folder with no bag in it, gets its own entry with the error text."""
    out: dict[str, str] = {}
    for arg in paths:
        matches = sorted(glob.glob(arg)) if glob.has_magic(arg) else [arg]
        if not matches:
            out.setdefault(str(Path(arg).absolute()), "no file or folder matches this pattern")
        for m in matches:
            p = Path(m).absolute()
            if _is_bag(p):
                out.setdefault(str(p), "")
            elif p.is_dir():
                found = []
                for root, dirs, _ in os.walk(p):
                    r = Path(root)
                    if _is_bag(r):
                        found.append(str(r))
                        dirs[:] = []
                    else:
                        dirs.sort()
                for f in found:
                    out.setdefault(f, "")
                if not found:
                    out.setdefault(str(p), "no bag folder (metadata.yaml or *.mcap) in this folder")
            elif p.exists():
                out.setdefault(str(p), "not a bag folder (a bag is a folder with metadata.yaml and its .mcap files)")
            else:
                out.setdefault(str(p), "no such file or folder")
    return sorted(out.items())


def content_hash(folder: str | Path) -> str:
    """sha256 over the relative names and bytes of every file in a bag folder ('' if unreadable)."""
    h = hashlib.sha256()
    root = Path(folder)
    try:
        files = sorted(q for q in root.rglob("*") if q.is_file())
        for q in files:
            h.update(str(q.relative_to(root)).encode() + b"\0")
            with open(q, "rb") as fh:
                h.update(hashlib.file_digest(fh, "sha256").digest())
    except OSError:
        return ""
    return h.hexdigest()


# -- one bag (runs in a worker) -------------------------------------------------------------------
def _row(task: BagTask, **kw) -> dict:
    row: dict[str, Any] = {name: None for name, _, _ in COLUMNS}
    row.update(bag=task.bag, namespace="", content_hash=task.content_hash, status="ok", error="", damage="",
               worker=f"{socket.gethostname()}:{os.getpid()}")
    row.update(kw)
    return row


def _read_series(reader, topics: list[str], fields=("position",)) -> dict[str, tuple]:
    """topic -> (stamps (K,), arrays per field (K, n)..., names) of JointState messages, decoded
    as arrays where they share a layout; duplicate stamps keep the last message."""
    from ..io.cdr import CdrError, decode_joint_state, decode_joint_states

    datas: dict[str, list[bytes]] = {t: [] for t in topics}
    for m in reader.messages([t for t in topics if t in reader.topics]):
        datas[m.topic].append(m.data)
    out = {}
    for t, msgs in datas.items():
        if not msgs:
            continue
        stamps, vals, names = [], [[] for _ in fields], None
        sizes = np.array([len(d) for d in msgs])
        for size in np.unique(sizes):
            idx = np.flatnonzero(sizes == size)
            rows = np.frombuffer(b"".join(msgs[i] for i in idx), np.uint8).reshape(len(idx), int(size))
            try:
                st, *arrs, nm, same = decode_joint_states(rows, fields)
            except CdrError:
                same = np.zeros(len(idx), bool)
            if same.any():
                stamps.append(st[same])
                for k, a in enumerate(arrs):
                    vals[k].append(a[same])
                names = names or list(nm)
            for i in idx[~same]:
                if fields != ("position",):
                    continue
                try:
                    s, v, nm = decode_joint_state(msgs[i])
                except CdrError:
                    continue
                stamps.append(np.array([s], np.int64))
                vals[0].append(v[None, :])
                names = names or list(nm)
        if not stamps:
            continue
        st = np.concatenate(stamps)
        if len({a.shape[1] for v in vals for a in v}) > 1:
            continue  # messages of different widths: not a usable series
        arrs = [np.concatenate(v) for v in vals]
        order = np.argsort(st, kind="stable")
        st, arrs = st[order], [a[order] for a in arrs]
        last = np.concatenate([st[1:] != st[:-1], [True]])  # the last message of each stamp, as a dict would keep
        out[t] = (st[last], *[a[last] for a in arrs], names or [])
    return out


def _episodes(t: np.ndarray, flags: np.ndarray, labels: list[str]) -> list[tuple[str, float, float]]:
    eps = []
    for j in range(flags.shape[1]):
        f = np.concatenate([[0], flags[:, j].astype(np.int8), [0]])
        up, down = np.flatnonzero(np.diff(f) == 1), np.flatnonzero(np.diff(f) == -1)
        for a, b in zip(up, down):
            eps.append((labels[j], float(t[a]), float(t[b - 1] - t[a])))
    return sorted(eps, key=lambda e: e[1])


def _finite(v) -> float | None:
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)


def namespace_row(task: BagTask, ns: str, res, est_reader, truth_reader, detection) -> dict:
    """The row of one namespace: the counters of ``run_offline``'s result, the flagged stretches,
    and the metrics against the true f where it was recorded (the rules of ``report``)."""
    from ..sim.metrics import compute_metrics, fault_windows_from_truth, seconds_from_start
    from ..sim.simulation import channel_names

    c = res.counters
    row = _row(task, namespace=ns, samples=int(res.samples), messages=int(res.messages_in), rejected=int(c.rejected),
               missing=int(c.missing), gaps=int(c.gaps), resets=int(c.resets), clipped=int(c.clipped),
               damage=res.damage or "", lost=int(res.lost))
    if res.samples == 0:  # e.g. every chunk damaged: nothing to report on, and it must show
        row.update(status="error", error="no sample could be estimated" + (f" ({res.damage})" if res.damage else ""),
                   has_truth=False, flagged_episodes=0, flagged="")
        return row
    est = _read_series(est_reader, [f"{ns}/f_hat", f"{ns}/residual", f"{ns}/x_hat"])
    truth = _read_series(truth_reader, [f"{ns}/f", f"{ns}/x"])
    fs = _read_series(est_reader, [f"{ns}/fault_state"], ("position", "effort")) if detection is not None else {}
    if f"{ns}/f_hat" not in est or f"{ns}/residual" not in est:
        row.update(has_truth=False, flagged_episodes=0, flagged="")
        return row
    keys = np.intersect1d(est[f"{ns}/f_hat"][0], est[f"{ns}/residual"][0])
    has_f = f"{ns}/f" in truth
    if has_f:
        keys = np.intersect1d(keys, truth[f"{ns}/f"][0])

    def at(series, name):
        if name not in series:
            return None
        st, v = series[name][0], series[name][1]
        pos = np.searchsorted(st, keys)
        ok = (pos < len(st)) & (st[np.minimum(pos, len(st) - 1)] == keys)
        return v[pos] if ok.all() else None

    f_hat, r = at(est, f"{ns}/f_hat"), at(est, f"{ns}/residual")
    labels = est[f"{ns}/f_hat"][2] or [f"u{j + 1}" for j in range(f_hat.shape[1])]
    t = seconds_from_start(keys)
    flags = None
    if f"{ns}/fault_state" in fs:
        st, _, effort, _ = fs[f"{ns}/fault_state"]
        pos = np.searchsorted(st, keys)
        if len(st) and np.all(st[np.minimum(pos, len(st) - 1)] == keys):
            flags = effort[pos] > 0.5
    eps = _episodes(t, flags, labels) if flags is not None else []
    row.update(duration_s=float(t[-1]) if len(t) else 0.0, flagged_episodes=len(eps),
               flagged="; ".join(f"{lab} {a:.3f}+{d:.3f}" for lab, a, d in eps[:20]) + ("; ..." if len(eps) > 20 else ""),
               has_truth=bool(has_f))
    if not has_f or not len(keys):
        return row
    f = at(truth, f"{ns}/f")
    windows = fault_windows_from_truth(t, f)
    x, x_hat = at(truth, f"{ns}/x"), at(est, f"{ns}/x_hat")
    met = compute_metrics(t, f, f_hat, windows, flags, x, x_hat, r, channel_names(labels))
    rmses = [fm.rmse for fm in met.faults if math.isfinite(fm.rmse)]
    delays = [fm.detection_delay for fm in met.faults if fm.detection_delay is not None]
    row.update(fault_windows=len(met.faults), detected=len(delays) if flags is not None else None,
               rmse_mean=_finite(float(np.mean(rmses))) if rmses else None, rmse_max=max(rmses) if rmses else None,
               delay_mean_s=float(np.mean(delays)) if delays else None, delay_max_s=max(delays) if delays else None,
               false_alarms=int(met.false_alarms.sum()) if flags is not None else None,
               isolation_errors=int(met.isolation_errors.sum()) if flags is not None else None,
               fault_free_rms_max=_finite(float(np.nanmax(met.fault_free_rms))) if np.isfinite(met.fault_free_rms).any() else None,
               metrics_json=json.dumps(metrics_dict(met), allow_nan=False))
    return row


def metrics_dict(met) -> dict:
    """A RunMetrics as plain JSON data (NaN as null)."""
    def clean(v):
        if isinstance(v, np.ndarray):
            return [clean(x) for x in v.tolist()]
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, (float, np.floating)):
            return float(v) if math.isfinite(v) else None
        if isinstance(v, np.integer):
            return int(v)
        return v

    return {"faults": [{k: clean(v) for k, v in vars(fm).items()} for fm in met.faults],
            "fault_free_rms": clean(met.fault_free_rms), "fault_free_max": clean(met.fault_free_max),
            "residual_fault_free_max": clean(met.residual_fault_free_max), "false_alarms": clean(met.false_alarms),
            "isolation_errors": clean(met.isolation_errors), "state_rmse": clean(met.state_rmse),
            "duration": clean(met.duration)}


def process_bag(task: BagTask) -> list[dict]:
    """One bag through the offline pipeline, every namespace: its rows. Never raises for a bad
    bag (the row says what was wrong)."""
    from ..io.bag import BagReader
    from ..io.gains import load_gains
    from .offline import namespaces_in, run_offline

    t0 = time.perf_counter()
    if task.error:
        return [_row(task, status="error", error=task.error, seconds=0.0)]
    work = Path(tempfile.mkdtemp(prefix="apo_batch_"))
    try:
        gains = work / "gains.yaml"
        gains.write_text(task.gains_text, encoding="utf-8")
        detection = load_gains(gains).detection
        reader = BagReader(task.bag)
        names = namespaces_in(reader)
        if task.namespace:
            want = task.namespace.rstrip("/")
            if want not in names:
                raise ApoError(f"no {want}/u, /y and /theta in the bag (namespaces with them: {names})", task.bag)
            names = [want]
        if not names:
            raise ApoError("no namespace with u, y and theta in the bag", task.bag)
        rows = []
        for ns in names:
            if task.outputs:
                tag = hashlib.sha256(task.bag.encode()).hexdigest()[:8]
                out = Path(task.outputs) / f"{Path(task.bag).name}_{tag}{ns.replace('/', '_')}"
                if out.exists():
                    shutil.rmtree(out)
            else:
                out = work / f"out{len(rows)}"
            res = run_offline(task.bag, out, gains, ns, outputs_only=True, reading="thread")  # a core per bag already
            rows.append(namespace_row(task, ns, res, BagReader(out), reader, detection))
        for r in rows:
            r["seconds"] = time.perf_counter() - t0
        return rows
    except ApoError as exc:
        return [_row(task, status="error", error=str(exc), seconds=time.perf_counter() - t0)]
    except (OSError, ValueError, MemoryError) as exc:  # a bag bad in a way no check names: still its row only
        return [_row(task, status="error", error=f"{type(exc).__name__}: {exc}", seconds=time.perf_counter() - t0)]
    finally:
        shutil.rmtree(work, ignore_errors=True)


# -- the table ------------------------------------------------------------------------------------
def _schema():
    import pyarrow as pa

    return pa.schema([(name, getattr(pa, typ)()) for name, typ, _ in COLUMNS])


def read_results(folder: str | Path) -> list[dict]:
    """The rows of an existing results folder ([] if there is none)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = Path(folder) / RESULTS_PARQUET
    if not p.exists():
        return []
    try:
        table = pq.read_table(p)
    except (OSError, pa.ArrowException) as exc:
        raise ParameterError(f"not a results file ({exc}); use another -o or remove it", str(p)) from None
    missing = [n for n, _, _ in COLUMNS if n not in table.column_names]
    if missing:
        raise ParameterError(f"not a batch results file (no column {missing[0]!r})", str(p))
    return table.select([n for n, _, _ in COLUMNS]).to_pylist()


def write_results(folder: str | Path, rows: list[dict]) -> tuple[Path, Path]:
    """``bags.parquet`` and ``bags.csv`` in ``folder``, each written atomically."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from ..files import atomic_write_bytes

    table = pa.Table.from_pylist(rows, schema=_schema())
    folder = Path(folder)
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    atomic_write_bytes(folder / RESULTS_PARQUET, buf.getvalue().to_pybytes())
    sink = io.BytesIO()
    pcsv.write_csv(table, sink)
    atomic_write_bytes(folder / RESULTS_CSV, sink.getvalue())
    return folder / RESULTS_PARQUET, folder / RESULTS_CSV


def run_batch(paths: list[str], out: str | Path, gains_path: str | Path, namespace: str | None = None,
              force: bool = False, engine: str = "auto", address: str | None = None, workers: int | None = None,
              outputs: str | Path | None = None, progress=None) -> BatchResult:
    """Every bag under ``paths`` through the offline pipeline; the table into ``out``.

    Parameters
    ----------
    paths : list of str
        Bag folders, folders to search for bags, or globs.
    out : str or Path
        The results folder (``bags.parquet``, ``bags.csv``); rows of unchanged bags are kept.
    gains_path : str or Path
        A gains file (checked here; its text travels with every task).
    namespace : str, optional
        Only this namespace of each bag (default: every one with u, y, θ).
    force : bool
        Run every bag again, even unchanged ones.
    engine, address, workers
        Where the tasks run (jobs/engine.py).
    outputs : str or Path, optional
        Keep each bag's output bag (x_hat, residual, f_hat, fault_state) in this folder.
    progress : callable(done, total), optional
        Bags finished so far and in all.

    Returns
    -------
    BatchResult
    """
    from ..io.gains import load_gains

    t0 = time.perf_counter()
    load_gains(gains_path)  # a bad gains file stops here, named, before any work
    gains_text = Path(gains_path).read_text(encoding="utf-8")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParameterError("the results go into a folder; this is a file", str(out))
    old = read_results(out)
    if not paths:
        raise ParameterError("no bag given", "PATH")
    found = find_bags(paths)
    if outputs is not None:
        Path(outputs).mkdir(parents=True, exist_ok=True)
        outputs = str(Path(outputs).absolute())
    kept: dict[str, list[dict]] = {}
    for r in old:
        kept.setdefault(r["bag"], []).append(r)
    tasks, keep_rows = [], []
    for bag, err in found:
        h = content_hash(bag) if not err else ""
        prev = kept.get(bag, [])
        if (not force and prev and all(r["content_hash"] == h and r["status"] in ("ok", "error") for r in prev)
                and (not namespace or all(r["namespace"] in ("", namespace.rstrip("/")) for r in prev))):
            keep_rows += prev
            continue
        tasks.append(BagTask(bag, h, gains_text, namespace, outputs, err))
    done_bags = {t.bag for t in tasks} | {r["bag"] for r in keep_rows}
    others = [r for r in old if r["bag"] not in done_bags]  # rows of bags not given this time stay too
    new_rows: list[dict] = []
    info: list[EngineInfo] = []
    total = len(tasks)
    if progress is not None:
        progress(0, total)
    for n_done, (i, res) in enumerate(run_tasks(process_bag, tasks, engine, address, workers, info), 1):
        if isinstance(res, TaskFailure):
            res = [_row(tasks[i], status="failed", error=res.error, worker="")]
        new_rows += res
        if progress is not None:
            progress(n_done, total)
    rows = sorted(others + keep_rows + new_rows, key=lambda r: (r["bag"], r["namespace"] or ""))
    out.mkdir(parents=True, exist_ok=True)
    pq_path, csv_path = write_results(out, rows)
    return BatchResult(rows, len(tasks), len(found) - len(tasks), sum(r["status"] != "ok" for r in new_rows),
                       pq_path, csv_path, info[0] if info else None, time.perf_counter() - t0, new_rows)
