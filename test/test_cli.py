"""The design and simulate commands as a user runs them: exit codes, messages, files."""
import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from apo_ros.io.gains import load_gains
from apo_ros.core.model import load_model
from apo_ros.jobs.design import Calibration, run_design
from conftest import ROOT, edited

PY = sys.executable


def run(*args, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([PY, "-m", "apo_ros", *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_design_writes_a_verified_gains_file(tmp_path):
    out = tmp_path / "g.yaml"
    p = run("design", "config/circuit.yaml", "-o", out)
    assert p.returncode == 0, p.stderr
    assert "verification (independent of the solver)" in p.stdout and "FAIL" not in p.stdout
    gf = load_gains(out)
    assert gf.gains.kind == "apo" and gf.provenance["model_sha256"]
    from test_gains import ros_tools_mismatches

    assert ros_tools_mismatches(out) == []  # `ros2 param load` reads every value as the node holds it


def _small(**kw):
    doc = dict(E=[[1.0, 0.0], [0.0, 1.0]], A=[[-1.0, 0.5], [0.0, -2.0]], B=[[1.0], [0.0]],
               C=[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], H=[[0.0], [0.0], [1.0]], R=[[0.0], [1.0]])
    doc.update(kw)
    return doc


BAD = {
    "wrong shape": (lambda c: edited(c, H=[[2.0], [1.0]]), 2, "H"),
    "NaN": (lambda c: edited(c, C=[[1.0, 0.0, 0.0, float("nan")], [0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]), 2, "C[0][3]"),
    "singular pencil": (lambda c: _small(E=[[1.0, 0.0], [0.0, 0.0]], A=[[-1.0, 0.0], [0.0, 0.0]]), 2, "pencil"),
    "index-2 pencil": (lambda c: _small(E=[[0.0, 1.0], [0.0, 0.0]], A=[[1.0, 0.0], [0.0, 1.0]]), 2, "index >= 2"),
    "A1": (lambda c: _small(B=[[0.0], [0.0]]), 3, "A1"),
    "A2 (7)": (lambda c: _small(A=[[-1.0, 0.0], [0.0, -2.0]], C=[[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]), 3, "A2 (7)"),
    "A2 (8)": (lambda c: _small(E=[[1.0, 0.0], [0.0, 0.0]], A=[[-1.0, 1.0], [0.0, -1.0]],
                                 C=[[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]), 3, "A2 (8)"),
    "A4": (lambda c: _small(C=[[1.0, 0.0], [0.0, 1.0]], H=[[1.0, 0.0], [0.0, 1.0]], R=[[0.0, 0.0], [1.0, 0.0]]), 3, "A4"),
    "A5": (lambda c: _small(E=[[1.0, 0.0], [0.0, 0.0]], A=[[-1.0, 1.0], [0.0, -1.0]],
                            C=[[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]], H=[[1.0], [1.0], [0.0]]), 3, "A5"),
    "rank SCF": (lambda c: _small(C=[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], H=[[1.0], [0.0], [1.0]]), 3, "rank(S C F)"),
    # used to fail only in the LMI ("infeasible"): the invariant-zero check names the mode and the state
    "unobservable error mode": (lambda c: _small(A=[[-1.0, 0.0], [0.0, 1.0]], C=[[1.0, 0.0], [0.0, 1.0]],
                                                 H=[[0.0], [1.0]], R=[[0.0], [0.0]]), 3, "an error in x2 is seen by no output"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_model_fails_clearly_and_writes_nothing(tmp_path, circuit_doc, case):
    make, code, needle = BAD[case]
    model = tmp_path / "bad.yaml"
    model.write_text(yaml.safe_dump(make(circuit_doc)))
    out = tmp_path / "gains.yaml"
    p = run("design", model, "-o", out)
    assert p.returncode == code, (p.returncode, p.stderr)
    assert needle in p.stderr and "error" in p.stderr, p.stderr
    if code == 2:  # a bad file names the file and the field
        assert str(model) in p.stderr
    assert "no gains file written" in p.stderr or code != 4
    assert not out.exists()


def test_failed_design_keeps_a_good_gains_file(tmp_path, circuit_doc):
    out = tmp_path / "gains.yaml"
    assert run("design", "config/circuit.yaml", "-o", out).returncode == 0
    good = out.read_bytes()
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(BAD["unobservable error mode"][0](circuit_doc)))
    assert run("design", bad, "-o", out).returncode == 3
    assert out.read_bytes() == good
    p = run("design", "config/circuit.yaml", "--sigma", "1e-6", "--gain-scale", "1", "-o", out)  # an infeasible LMI
    assert p.returncode == 4 and "no gains file written" in p.stderr and "LMI diagnosis" in p.stdout, p.stderr
    assert out.read_bytes() == good


def test_fault_blind_T1_is_refused(tmp_path):
    p = run("design", "config/circuit.yaml", "--t1", "pinv", "-o", tmp_path / "g.yaml")
    assert p.returncode == 3 and "blind to faults" in p.stderr
    assert not (tmp_path / "g.yaml").exists()


def test_papers_printed_gains_are_rejected():
    p = run("design", "config/circuit.yaml", "--t1", "pinv", "--check-paper-gains")
    assert p.returncode == 4 and "N_2 is unstable" in p.stderr, p.stderr


@pytest.mark.parametrize("path, kind, model", [
    ("config/circuit_apo.yaml", "apo", "config/circuit.yaml"),
    ("config/circuit_pipo.yaml", "pipo", "config/circuit.yaml"),
    ("config/circuit3_apo.yaml", "apo", "config/circuit3.yaml"),
])
def test_shipped_gains_are_reproducible(path, kind, model):
    shipped = load_gains(ROOT / path)
    assert shipped.provenance["command"].startswith(f"design {model}")
    # the shipped file was designed from the model file as it is now
    assert shipped.provenance["model_sha256"] == hashlib.sha256((ROOT / model).read_bytes()).hexdigest()
    assert shipped.model.digest == load_model(ROOT / model).digest
    again = run_design(ROOT / model, kind, calibration=Calibration()).gains_file
    for name in ("K", "N", "L", "G", "T1", "T2", "S", "U" if kind == "apo" else "KI"):
        a, b = getattr(shipped.gains, name), getattr(again.gains, name)
        assert np.allclose(a, b, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(a).max())), name
    assert np.allclose(shipped.detection.threshold, again.detection.threshold, rtol=1e-3)


def test_simulate_prints_the_table_and_writes_figures(tmp_path):
    p = run("simulate", "--duration", "17", "--noise-std", "0.01", "--out", tmp_path)
    assert p.returncode == 0, p.stderr
    assert "detection delay" in p.stdout and "APO" in p.stdout and "PIPO" in p.stdout
    assert "fault-free run (17 s): f_hat RMS" in p.stdout
    names = sorted(f.name for f in tmp_path.glob("*.png"))
    # every residual that is not zero throughout: the circuit's r3 too (S removes only the direction of H)
    assert names == ["fig2_residual_r1.png", "fig3_residual_r2.png", "fig3_residual_r3.png", "fig4_fault_f1.png",
                     "fig5_fault_f2.png"]


def test_simulate_bad_scenario_names_the_field(tmp_path):
    sc = tmp_path / "s.yaml"
    sc.write_text("format: apo_ros/scenario/1\ninputs:\n  e1: [{sine: {amplitude: 1.0}}]\n")
    p = run("simulate", "--scenario", sc, "--no-plots")
    assert p.returncode == 2 and "inputs.e1[0].sine" in p.stderr and "omega" in p.stderr


def test_the_example_runs_on_the_public_api(tmp_path):
    """examples/design_and_simulate.py uses only `import apo_ros`: design, simulate, plot."""
    text = (ROOT / "examples" / "design_and_simulate.py").read_text()
    assert "from apo_ros" not in text and "apo_ros." in text
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = tmp_path / "example.png"
    p = subprocess.run([PY, str(ROOT / "examples" / "design_and_simulate.py"), "--out", str(out)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr
    assert "f1 (e1): RMSE" in p.stdout and "detected after" in p.stdout and out.stat().st_size > 10_000


def test_help_shows_the_documented_api():
    p = subprocess.run([PY, "-c", "import apo_ros; help(apo_ros)"], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, PYTHONPATH=str(ROOT), PAGER="cat"))
    assert p.returncode == 0, p.stderr
    import apo_ros

    for name in ("load_model", "design_apo", "ObserverCore", "EstimatorPipeline", "simulate", "run_offline"):
        assert name in apo_ros.__all__ and name in p.stdout
    for name in apo_ros.__all__:  # every exported name is documented
        obj = getattr(apo_ros, name)
        if name != "__version__":
            assert (obj.__doc__ or "").strip(), name


def test_output_closed_by_its_reader_ends_quietly_with_141(tmp_path):
    """``apo_ros offline ... | head -1``: the reader closes the pipe; the command's work is done
    (the bag complete), it ends with 141 (as a shell reports SIGPIPE) and no traceback."""
    out = tmp_path / "out"
    p = subprocess.Popen([PY, "-m", "apo_ros", "offline", ROOT / "bags" / "paper_circuit", "-o", out], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    p.stdout.close()  # as head does after its line (here: before the first)
    try:
        err = p.stderr.read().decode()
        p.wait(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 141 and err == "", (p.returncode, err)
    assert (out / "metadata.yaml").exists() and list(out.glob("*.mcap"))
