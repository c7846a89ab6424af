"""The example plugin works as a user would use it: discovered, configured, correct."""

import numpy as np
import pytest

from labelprop.labelsets import load_label_set
from labelprop.registry import Registry
from labelprop.stages import RunContext
from labelprop.types import ReferenceCloud


def test_discovered_from_its_entry_point():
    entry = Registry.discover().get("propagator", "nearest_neighbour")
    assert entry.distribution == "labelprop-example"


def test_nearest_label_and_confidence():
    from labelprop_example import NearestNeighbourPropagator

    prop = NearestNeighbourPropagator(radius=0.3, d_p=0.3, min_confidence=0.5)
    prop.bind(RunContext(label_set=load_label_set("semantickitti")))
    road, car = 8, 0
    ref = ReferenceCloud(
        points=np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.float32),
        labels=np.array([road, car, road]), confidences=np.array([1.0, 1.0, 0.5], np.float32),
        frames=np.zeros(3, np.int64),
    )
    pts = np.array([[0.1, 0, 0], [1.05, 0, 0], [2.0, 0, 0], [5, 5, 5]], np.float32)
    out = prop.propagate(ref, pts)
    # road at 0.1 m: conf exp(-1/9); the car (dynamic) and the weak road (0.5) are not propagated
    assert out.labels.tolist() == [road, -1, -1, -1]
    assert out.confidences[0] == pytest.approx(np.exp(-(0.1**2) / 0.09), rel=1e-5)
