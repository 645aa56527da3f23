"""Shared fixtures: the paper's circuit, its designs (real Clarabel solves), small model builders."""
from __future__ import annotations

import copy
from pathlib import Path

import pytest

from apo_ros.core.design import ApoOptions, design_apo
from apo_ros.files import load_yaml
from apo_ros.core.model import load_model, model_from_dict
from apo_ros.core.pipo import PipoOptions, design_pipo

ROOT = Path(__file__).resolve().parents[1]
CIRCUIT = ROOT / "config" / "circuit.yaml"


@pytest.fixture(scope="session")
def circuit():
    return load_model(CIRCUIT)


@pytest.fixture(scope="session")
def circuit_doc():
    return load_yaml(CIRCUIT)


@pytest.fixture(scope="session")
def apo_design(circuit):
    return design_apo(circuit, ApoOptions())


@pytest.fixture(scope="session")
def pipo_design(circuit):
    return design_pipo(circuit, PipoOptions())


def edited(doc: dict, **changes) -> dict:
    """A deep copy of a model document with top-level fields replaced (None deletes)."""
    out = copy.deepcopy(doc)
    for k, v in changes.items():
        if v is None:
            out.pop(k, None)
        else:
            out[k] = v
    return out


def small_model(**kw):
    """A 2-state ODE model that satisfies every assumption; override fields to break one."""
    doc = dict(
        E=[[1.0, 0.0], [0.0, 1.0]],
        A=[[-1.0, 0.5], [0.0, -2.0]],
        B=[[1.0], [0.0]],
        C=[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
        H=[[0.0], [0.0], [1.0]],
        R=[[0.0], [1.0]],
        parameters=[],
    )
    doc.update(kw)
    return model_from_dict(doc, "small")
