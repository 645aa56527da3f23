"""The reliability catalogue (test/catalogue.py), loaders under fuzzing, safe YAML only."""
import re

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apo_ros.errors import ApoError
from catalogue import CASES, GAINS, REFERENCE, markdown
from conftest import ROOT


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_catalogue_case(case, tmp_path):
    if case.bound is None:
        kind, text = case.run(tmp_path)
    else:  # a hostile-input case: its time and peak memory (tracemalloc: Python and numpy) measured
        import time
        import tracemalloc

        tracemalloc.start()
        t0 = time.perf_counter()
        try:
            kind, text = case.run(tmp_path)
            seconds = time.perf_counter() - t0
            peak = tracemalloc.get_traced_memory()[1] / 2**20
        finally:
            tracemalloc.stop()
        assert seconds <= case.bound[0] and peak <= case.bound[1], (case.id, f"{seconds:.2f} s, {peak:.1f} MiB")
    assert case.expect in text, (case.id, text[:2000])


def test_catalogue_is_large_and_in_the_docs():
    assert len(CASES) >= 25 and len({c.id for c in CASES}) == len(CASES)
    assert len({c.area for c in CASES}) >= 6
    doc = (ROOT / "docs" / "reliability.md").read_text()
    assert markdown() in doc, "docs/reliability.md is out of date: .venv/bin/python tools/gen_docs.py"


def test_only_safe_yaml_loaders():
    bad = re.compile(r"yaml\.(load|unsafe_load|full_load|load_all)\(|Loader\s*=\s*yaml\.(Loader|UnsafeLoader|FullLoader)")
    for path in list((ROOT / "apo_ros").rglob("*.py")) + list((ROOT / "bench").rglob("*.py")):
        assert not bad.search(path.read_text()), path


# ---------------------------------------------------------------------------------------------
# fuzzing: whatever comes in, the loaders raise only the project's errors

yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True) | st.text(max_size=12),
    lambda kids: st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=8), kids, max_size=5),
    max_leaves=30)
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@FUZZ
@given(doc=yaml_values)
def test_fuzz_model_documents(doc):
    from apo_ros.core.model import model_from_dict

    try:
        model_from_dict(doc, "fuzz")
    except ApoError:
        pass


@FUZZ
@given(data=st.data())
def test_fuzz_mutated_circuit_model(data):
    """The real model with one field replaced by anything."""
    from apo_ros.core.model import model_from_dict

    doc = yaml.safe_load((ROOT / "config" / "circuit.yaml").read_text())
    key = data.draw(st.sampled_from(sorted(doc)))
    doc[key] = data.draw(yaml_values)
    try:
        model_from_dict(doc, "fuzz")
    except ApoError:
        pass


GAINS_FLAT = None


def _flat_gains():
    global GAINS_FLAT
    if GAINS_FLAT is None:
        from apo_ros.io.gains import _flatten

        GAINS_FLAT = _flatten(yaml.safe_load(GAINS.read_text())["/**"]["ros__parameters"])
    return dict(GAINS_FLAT)


@FUZZ
@given(data=st.data())
def test_fuzz_gains_parameters(data):
    from apo_ros.io.gains import gains_from_flat

    flat = _flat_gains()
    for _ in range(data.draw(st.integers(1, 3))):
        key = data.draw(st.sampled_from(sorted(flat)))
        flat[key] = data.draw(yaml_values | st.lists(st.floats(allow_nan=True), max_size=20))
    try:
        gains_from_flat(flat, "fuzz")
    except ApoError:
        pass


@FUZZ
@given(text=st.text(max_size=300))
def test_fuzz_gains_text(text):
    from apo_ros.io.gains import load_gains_text

    try:
        load_gains_text(text, "fuzz")
    except ApoError:
        pass


@FUZZ
@given(data=st.binary(max_size=200))
def test_fuzz_cdr_decoder(data):
    from apo_ros.io.cdr import CdrError, decode_joint_state

    try:
        decode_joint_state(data)
    except CdrError:
        pass


MCAP_BYTES = None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_bag_reader(tmp_path_factory, data):
    """The reference bag with its MCAP file cut and scribbled on, its metadata mangled."""
    global MCAP_BYTES
    from apo_ros.io.bag import BagReader

    if MCAP_BYTES is None:
        MCAP_BYTES = (REFERENCE / "paper_circuit_0.mcap").read_bytes()
    folder = tmp_path_factory.mktemp("fuzzbag")
    blob = bytearray(MCAP_BYTES[: data.draw(st.integers(0, len(MCAP_BYTES)))])
    for _ in range(data.draw(st.integers(0, 4))):
        if blob:
            at = data.draw(st.integers(0, len(blob) - 1))
            chunk = data.draw(st.binary(min_size=1, max_size=64))
            blob[at:at + len(chunk)] = chunk
    (folder / "paper_circuit_0.mcap").write_bytes(bytes(blob))
    meta = (REFERENCE / "metadata.yaml").read_text()
    if data.draw(st.booleans()):
        doc = yaml.safe_load(meta)
        key = data.draw(st.sampled_from(sorted(doc["rosbag2_bagfile_information"])))
        doc["rosbag2_bagfile_information"][key] = data.draw(yaml_values)
        meta = yaml.safe_dump(doc)
    (folder / "metadata.yaml").write_text(meta)
    try:
        r = BagReader(folder)
        for m in r.messages():
            assert isinstance(m.data, bytes)
    except ApoError:
        pass
