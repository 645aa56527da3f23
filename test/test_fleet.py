"""``apo_ros batch`` on a real local Ray cluster (a head and one worker node, `ray start`, bound to
127.0.0.1 inside the test's private network namespace) over six small simulated MCAP bags, one
of them damaged: one row per bag, the damaged one with its error, every other row's f_hat
metrics equal to those of ``offline`` + ``report`` on the same bag; re-running skips unchanged
bags (path and content hash), ``--force`` runs them all again, and a changed bag runs again."""
from __future__ import annotations

import copy
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest

from apo_ros.core.model import load_model
from apo_ros.jobs.report import make_report
from apo_ros.jobs.scenario_bag import write_scenario_bag
from apo_ros.sim.scenario import PAPER_SCENARIO, scenario_from_dict
from conftest import ROOT

VENV_BIN = Path(sys.executable).parent
APO_ROS = str(VENV_BIN / "apo_ros")
GAINS = ROOT / "config" / "circuit_apo.yaml"

pytestmark = pytest.mark.skipif(os.environ.get("APO_NETNS") != "private",
                                reason="starts Ray: run inside tools/netns.sh --private (the network rule)")


def _bag(folder: Path, seed: int, channel: str, model) -> None:
    doc = copy.deepcopy(PAPER_SCENARIO)
    doc.update(duration=6.0, seed=seed, noise={"std": 0.005})
    doc["faults"] = {channel: [{"start": 2.5, "end": 3.5, "gain": 0.35}]}
    write_scenario_bag(folder, model, scenario_from_dict(doc, model), namespace="/robot")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Five good bags (faults on e1 or e2, seeded) and one whose MCAP is overwritten with junk."""
    root = tmp_path_factory.mktemp("fleet")
    model = load_model(ROOT / "config" / "circuit.yaml")
    for i in range(5):
        _bag(root / "bags" / f"robot{i}", 20 + i, "e1" if i % 2 == 0 else "e2", model)
    bad = root / "bags" / "robot5_damaged"
    shutil.copytree(root / "bags" / "robot0", bad)
    mcap = next(bad.glob("*.mcap"))
    mcap.write_bytes(np.random.default_rng(0).integers(0, 256, mcap.stat().st_size, dtype=np.uint8).tobytes())
    return root, model


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pids: set[int]) -> set[int]:
    """Every live descendant of ``pids`` (from /proc), so the cluster's own processes are
    ended by their ids and nothing else."""
    parent = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    out, todo = set(), set(pids)
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parent.items() if pp == p and c not in out}
        out |= kids
        todo |= kids
    return out


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """`ray start --head` and one `ray start --address` worker node, both on 127.0.0.1, one CPU
    each, with an authentication token of their own; ended by process id afterwards."""
    tmp = Path(f"/tmp/apo_rt_{secrets.token_hex(3)}")  # short: Ray's socket paths must fit 107 bytes
    tmp.mkdir()
    port = _free_port()
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN=secrets.token_hex(32))
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--disable-usage-stats", "--block"]
    procs = [subprocess.Popen([str(VENV_BIN / "ray"), "start", "--head", f"--port={port}", "--include-dashboard=false",
                               f"--temp-dir={tmp}", *common], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)]
    address = f"127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:  # the head is up when its GCS port answers
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            assert time.monotonic() < deadline and procs[0].poll() is None, "the Ray head did not start"
            time.sleep(0.3)
    procs.append(subprocess.Popen([str(VENV_BIN / "ray"), "start", f"--address={address}", *common], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    check = ("import ray, sys, time\nray.init(address=sys.argv[1], log_to_driver=False)\n"
             "t = time.monotonic()\nwhile len([n for n in ray.nodes() if n['Alive']]) < 2:\n"
             "    assert time.monotonic() - t < 90, ray.nodes()\n    time.sleep(0.3)\n"
             "print(len([n for n in ray.nodes() if n['Alive']]), ray.cluster_resources().get('CPU'))\n")
    r = subprocess.run([sys.executable, "-c", check, address], env=env, capture_output=True, text=True, timeout=150)
    try:
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.split()[-2:] == ["2", "2.0"], r.stdout  # head + one worker node, a CPU each
        yield address, env
    finally:
        pids = {p.pid for p in procs}
        everything = pids | _children(pids)
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        end = time.monotonic() + 3.0  # a disposable cluster: 3 s in all to stop by itself (it took up to 30), then SIGKILL
        for p in procs:
            try:
                p.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        time.sleep(0.5)
        for pid in everything:  # whatever of the cluster is still there, by its id
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(tmp, ignore_errors=True)


def _batch(args, env, timeout=240):
    r = subprocess.run([APO_ROS, "batch", *map(str, args), "--gains", str(GAINS)], capture_output=True, text=True,
                       timeout=timeout, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def _rows(results: Path) -> list[dict]:
    return pq.read_table(results / "bags.parquet").to_pylist()


def test_batch_on_a_ray_cluster_equals_offline_per_bag(fleet, ray_cluster, tmp_path):
    root, model = fleet
    address, env = ray_cluster
    res = tmp_path / "results"
    r = _batch([root / "bags", "-o", res, "--ray", address], env)
    assert "6 bags run, 0 unchanged" in r.stdout and "on ray (" in r.stdout, r.stdout
    rows = _rows(res)
    assert len(rows) == 6 and len(pcsv.read_csv(res / "bags.csv")) == 6
    by_bag = {Path(r["bag"]).name: r for r in rows}
    bad = by_bag.pop("robot5_damaged")
    assert bad["status"] == "error" and "not an MCAP file" in bad["error"], bad
    assert len({r["worker"].rpartition(":")[2] for r in by_bag.values()}) >= 1
    for name, row in sorted(by_bag.items()):
        assert row["status"] == "ok" and row["error"] == "" and row["samples"] == 6000, row
        assert row["fault_windows"] == 1 and row["detected"] == 1 and row["false_alarms"] == 0, row
        assert row["flagged_episodes"] >= 1 and row["flagged"].startswith("e1" if name in ("robot0", "robot2", "robot4") else "e2")
        # the same bag through `offline` and `report`, as a user would run them
        out = tmp_path / f"offline_{name}"
        p = subprocess.run([APO_ROS, "offline", str(root / "bags" / name), "-o", str(out), "--gains", str(GAINS)],
                           capture_output=True, text=True, timeout=120, env=env)
        assert p.returncode == 0, p.stderr
        ref = make_report(out, tmp_path / f"report_{name}").metrics["/robot"]
        got = json.loads(row["metrics_json"])
        assert len(got["faults"]) == len(ref.faults) == 1
        for fm, g in zip(ref.faults, got["faults"]):
            for key in ("channel", "start", "end", "amplitude", "f_rms", "rmse", "max_err", "recovery"):
                assert g[key] == getattr(fm, key), (name, key)
        for key in ("fault_free_rms", "fault_free_max", "state_rmse"):
            assert np.array_equal(np.array(got[key], float), getattr(ref, key), equal_nan=True), (name, key)
            assert np.isfinite(getattr(ref, key)).all(), (name, key)
        assert got["residual_fault_free_max"] == ref.residual_fault_free_max
        assert row["rmse_max"] == ref.faults[0].rmse and 0 < row["rmse_max"] < 0.5

    # the same run again: nothing to do, the table unchanged
    r = _batch([root / "bags", "-o", res, "--engine", "processes"], env)
    assert "0 bags run, 6 unchanged and skipped" in r.stdout, r.stdout
    assert _rows(res) == rows
    # one bag changed (re-recorded with another seed): only it runs again
    shutil.rmtree(root / "bags" / "robot1")
    _bag(root / "bags" / "robot1", 99, "e2", model)
    r = _batch([root / "bags", "-o", res, "--engine", "processes", "--workers", "1"], env)
    assert "1 bags run, 5 unchanged and skipped" in r.stdout, r.stdout
    new = {Path(r["bag"]).name: r for r in _rows(res)}
    assert new["robot1"]["content_hash"] != by_bag["robot1"]["content_hash"]
    assert new["robot1"]["rmse_max"] != by_bag["robot1"]["rmse_max"]
    assert {k: v for k, v in new.items() if k != "robot1"} == {Path(r["bag"]).name: r for r in rows if "robot1" not in r["bag"]}
    # --force: every bag again; a path that is no bag gets its own row
    r = _batch([root / "bags", root / "nothing_here", "-o", res, "--force", "--engine", "processes"], env)
    assert "7 bags run, 0 unchanged" in r.stdout, r.stdout
    rows = _rows(res)
    assert len(rows) == 7
    assert [r["error"] for r in rows if r["bag"].endswith("nothing_here")] == ["no such file or folder"]


def test_batch_bad_arguments_exit_2_with_the_field_named(fleet, tmp_path):
    root, _ = fleet
    r = subprocess.run([APO_ROS, "batch", str(root / "bags"), "-o", str(tmp_path / "r"), "--workers", "0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--workers" in r.stderr and "Traceback" not in r.stderr, r.stderr
    bad_gains = tmp_path / "g.yaml"
    bad_gains.write_text("not: [a gains file")
    r = subprocess.run([APO_ROS, "batch", str(root / "bags"), "-o", str(tmp_path / "r"), "--gains", str(bad_gains)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and str(bad_gains) in r.stderr and "Traceback" not in r.stderr, r.stderr
    (tmp_path / "file").write_text("x")
    r = subprocess.run([APO_ROS, "batch", str(root / "bags"), "-o", str(tmp_path / "file")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "folder" in r.stderr and "Traceback" not in r.stderr, r.stderr
