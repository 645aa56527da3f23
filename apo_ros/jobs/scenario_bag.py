"""A recording made from the plant simulation (no ROS): u, y, θ, x and f of one namespace as the
recorder records the plant node (JointState stamped with the sample's time, logged 50 µs later),
chunked and indexed like a closed recording. For the fleet tests and benchmarks, and to try
``batch`` without a robot."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.model import PlantModel
from ..sim.scenario import Scenario, ScenarioStream

LATENCY_NS = 50_000  # log time = stamp + 50 µs, as if received a little after it was stamped
T0_NS = 1_765_000_000_000_000_000  # a plausible wall-clock time for the first stamp


def write_scenario_bag(folder: str | Path, model: PlantModel, sc: Scenario, namespace: str = "/robot",
                       t0_ns: int = T0_NS, compression: str = "zstd", block: int = 20_000, progress=None) -> int:
    """Simulate ``sc`` on ``model`` and record it into a new bag folder.

    Parameters
    ----------
    folder : str or Path
        The new bag folder.
    model : PlantModel
    sc : Scenario
        Its duration, rate, seed, faults...: the recording's.
    namespace : str
        Of the topics (``{namespace}/u``, ``/y``, ``/theta``, ``/x``, ``/f``).
    t0_ns : int
        [ns] stamp of the first sample.
    compression : {"none", "zstd", "lz4"}
    block : int
        Samples simulated and written at a time (memory).
    progress : callable(done, total), optional
        Called after each block with the samples written so far.

    Returns
    -------
    int
        Samples written.
    """
    from ..io.bag import INFINITE_TIME, BagWriter
    from ..io.cdr import JOINT_STATE, JointStateEncoder, header_stamps

    qos = [{"history": "keep_last", "depth": 1000, "reliability": "reliable", "durability": "volatile",
            "deadline": INFINITE_TIME, "lifespan": INFINITE_TIME, "liveliness": "automatic",
            "liveliness_lease_duration": INFINITE_TIME, "avoid_ros_namespace_conventions": False}]
    lab = model.labels
    labels = {"u": lab.inputs, "y": lab.outputs, "theta": tuple(q.name for q in model.parameters),
              "x": lab.states, "f": lab.faults}
    enc = {t: JointStateEncoder(list(v), len(v)) for t, v in labels.items()}
    topics = [f"{namespace.rstrip('/')}/{t}" for t in labels]
    stream = ScenarioStream(model, sc, t0_ns=t0_ns)
    n = sc.n_samples
    with BagWriter(folder, compression=compression, metadata_every=0, crash_safe=False) as w:
        for t in topics:
            w.add_topic(t, JOINT_STATE, qos)
        done = 0
        while done < n:
            b = stream.next_block(min(block, n - done))
            series = {"u": b.u, "y": b.y, "theta": b.theta, "x": b.x, "f": b.f}
            st = header_stamps(b.t_ns)  # split once for the five topics
            rows = [(enc[t], st, series[t]) for t in labels]  # u, y, theta first, as the plant publishes
            w.write_samples(topics, rows, np.asarray(b.t_ns) + LATENCY_NS)
            done += len(b.t_ns)
            if progress is not None:
                progress(done, n)
    return n
