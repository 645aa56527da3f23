"""``apo_ros montecarlo``: 200 small seeded runs reproduce themselves exactly (another split of
the work, another worker count); the outcomes equal the simulation path's (``run_observer``) for
sampled runs; the thresholds chosen for a target false-alarm rate give, on a fresh independent
set of fault-free runs, a rate inside the stated confidence interval; bad spec files exit 2."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
import yaml

from apo_ros.core.evaluator import DetectionSettings
from apo_ros.core.model import load_model
from apo_ros.io.gains import load_gains
from apo_ros.jobs.montecarlo import draw_run, load_spec, scenario_document
from apo_ros.sim.scenario import run_plant, scenario_from_dict
from apo_ros.sim.simulation import run_observer
from conftest import ROOT

APO_ROS = str(Path(sys.executable).with_name("apo_ros"))
MODEL = ROOT / "config" / "circuit.yaml"
GAINS = ROOT / "config" / "circuit_apo.yaml"
SPEC = {"format": "apo_ros/montecarlo/1", "seed": 11, "duration": 4.0, "rate": 1000.0, "fault_free_fraction": 0.4,
        "faults": {"onset": [2.2, 2.5], "duration": [1.2, 1.5], "amplitude": [0.02, 2.0], "omega": [1.0, 30.0]},
        "noise_std": [0.005, 0.01], "thresholds": {"min_ratio": 0.03, "max_ratio": 3.0, "count": 31}}
TARGET = 300.0  # false alarms per hour: high enough that 0.04 h of fault-free runs count some


def _plain(table) -> list:
    def fix(v):
        if isinstance(v, float) and np.isnan(v):
            return "nan"
        return [fix(x) for x in v] if isinstance(v, list) else v
    return [{k: fix(v) for k, v in r.items()} for r in table.to_pylist()]


def _mc(args, timeout=300):
    r = subprocess.run([APO_ROS, "montecarlo", str(MODEL), *map(str, args)], capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    d = tmp_path_factory.mktemp("mc")
    spec = d / "spec.yaml"
    spec.write_text(yaml.safe_dump(SPEC))
    out = d / "a"
    _mc([GAINS, "--runs", 200, "-o", out, "--spec", spec, "--target-false-alarms", TARGET, "--engine", "processes",
         "--workers", 2])
    return d, spec, out


def test_200_runs_reproduce_exactly_and_match_the_simulation_path(first):
    d, spec, out = first
    again = d / "b"
    _mc([GAINS, "--runs", 200, "-o", again, "--spec", spec, "--target-false-alarms", TARGET, "--engine", "processes",
         "--workers", 1, "--chunk", 7, "--no-plots"])
    a, b = pq.read_table(out / "runs.parquet"), pq.read_table(again / "runs.parquet")
    assert a.num_rows == 200 and a.schema == b.schema and _plain(a) == _plain(b)  # every value, NaN == NaN
    assert (out / "roc.csv").read_bytes() == (again / "roc.csv").read_bytes()
    assert (out / "gains_300fa.yaml").read_text() == (again / "gains_300fa.yaml").read_text()
    sa, sb = (json.loads((o / "summary.json").read_text()) for o in (out, again))
    assert sa["chosen"].pop("gains") != sb["chosen"].pop("gains") and sa == sb  # all but where the copy went
    for name in ("roc.png", "delay_hist.png", "rmse_vs_frequency.png"):
        assert (out / name).stat().st_size > 5000, name
    rows = a.to_pylist()
    assert {r["shape"] for r in rows} == {"none", "step", "ramp", "sine"} and len({r["scenario_seed"] for r in rows}) == 200
    # a few runs again through the simulation path: same scenario, same flags and false alarms
    model = load_model(MODEL)
    gf = load_gains(GAINS)
    sp = load_spec(spec, model)
    for r in rows[:: 40]:
        draw = draw_run(sp, model, r["index"])
        sc = scenario_from_dict(scenario_document(sp, model, draw), model)
        run = run_observer("apo", gf.gains, run_plant(model, sc), sc, gf.detection)
        assert int(run.metrics.false_alarms.sum()) == r["false_alarms_at_gains"]
        if r["channel"] >= 0:
            fm = run.metrics.faults[0]
            assert fm.rmse == r["rmse"] or (np.isnan(fm.rmse) and np.isnan(r["rmse"]))
            assert (fm.detection_delay is not None) == r["detected_at_gains"]
            if fm.detection_delay is not None:
                assert fm.detection_delay == r["delay_at_gains"]


def test_chosen_thresholds_hold_on_fresh_fault_free_runs(first, tmp_path):
    d, _, out = first
    summary = json.loads((out / "summary.json").read_text())
    chosen = summary["chosen"]["actuators"]
    gains = out / "gains_300fa.yaml"
    gf = load_gains(gains)
    assert list(gf.detection.threshold) == [c["threshold"] for c in chosen]
    head = gains.read_text().split("/**:")[0]
    assert "200 runs" in head and summary["spec_sha256"] in head and "CI" in head
    roc = pcsv.read_csv(out / "roc.csv").to_pylist()
    for c in chosen:
        assert c["fa_per_hour"] <= TARGET and c["false_alarms"] > 0  # a real count, not an empty interval
        assert c["fa_ci"][0] < c["fa_per_hour"] < c["fa_ci"][1]
        curve = [r for r in roc if r["actuator"] == c["label"]]
        k = [r["threshold"] for r in curve].index(c["threshold"])
        assert k > 0 and curve[k - 1]["fa_per_hour"] > TARGET  # the next lower threshold of the grid is too low
    # fresh, independent fault-free runs (another seed, all fault-free) with the chosen gains
    fresh = dict(SPEC, seed=4242, fault_free_fraction=1.0)
    spec = tmp_path / "fresh.yaml"
    spec.write_text(yaml.safe_dump(fresh))
    _mc([gains, "--runs", 150, "-o", tmp_path / "fresh", "--spec", spec, "--engine", "processes", "--no-plots"])
    got = json.loads((tmp_path / "fresh" / "summary.json").read_text())
    assert got["fault_free_hours"] > 0.9 * summary["fault_free_hours"]
    for c, a in zip(chosen, got["actuators"]):
        assert a["threshold_at_gains"] == pytest.approx(c["threshold"], rel=1e-12)
        assert c["fa_ci"][0] <= a["fa_per_hour_at_gains"] <= c["fa_ci"][1], (c, a)


@pytest.mark.parametrize("doc, where", [
    ({"faults": {"shapes": ["square"]}}, "faults.shapes"),
    ({"duration": 1.0}, "duration"),
    ({"noise_std": [0.1, 0.0]}, "noise_std"),
    ({"thresholds": {"count": 1}}, "thresholds.count"),
    ({"faults": {"actuators": ["e9"]}}, "faults.actuators"),
    ({"colour": 1}, "colour"),
])
def test_bad_spec_exits_2_naming_the_field(doc, where, tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(doc))
    r = subprocess.run([APO_ROS, "montecarlo", str(MODEL), str(GAINS), "--runs", "2", "-o", str(tmp_path / "o"),
                        "--spec", str(spec)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and f"{spec}: {where}" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_gains_without_thresholds_are_refused(tmp_path):
    gf = load_gains(GAINS)
    assert isinstance(gf.detection, DetectionSettings)
    text = GAINS.read_text()
    cut = tmp_path / "g.yaml"
    doc = yaml.safe_load(text)
    doc["/**"]["ros__parameters"].pop("detection")
    cut.write_text(yaml.safe_dump(doc))
    r = subprocess.run([APO_ROS, "montecarlo", str(MODEL), str(cut), "--runs", "2", "-o", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "detection.threshold" in r.stderr and "Traceback" not in r.stderr, r.stderr
