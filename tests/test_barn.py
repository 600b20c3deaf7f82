"""The BARN challenge protocol: its world files, reference paths and score."""

import numpy as np
import pytest
from conftest import SHARED, requires_shared

from safetrack.barn import BARN_GOAL, BARN_START, barn_reference_path, barn_score
from safetrack.mapping.formats import load_barn_world
from safetrack.world import World


@requires_shared
def test_barn_world_and_reference_path():
    path = SHARED / "data/barn/world_0.world"
    w = load_barn_world(path)
    assert isinstance(w, World)
    assert len(w.circle_radii) == 209
    np.testing.assert_allclose(w.circle_radii, 0.075)
    assert w.signed_distance(np.array(BARN_START)) > 0
    ref = barn_reference_path(path)
    assert ref.shape[1] == 2
    assert ref[0, 1] == pytest.approx(5.075)


def test_barn_score_formula():
    ref = np.array([[-2.25, 5.0], [-2.25, 10.0]])
    s = barn_score(True, 30.0, ref)
    assert s["path_length"] == pytest.approx(10.0)
    assert s["optimal_time"] == pytest.approx(5.0)
    assert s["score"] == pytest.approx(5.0 / 30.0)
    assert barn_score(True, 1.0, ref)["score"] == pytest.approx(0.5)
    assert barn_score(False, 30.0, ref)["score"] == 0.0
    straight = barn_score(True, 40.0, None)
    assert straight["reference_path"] == "straight-line"
    assert straight["path_length"] == pytest.approx(BARN_GOAL[1] - BARN_START[1])
    assert straight["score"] == pytest.approx(5.0 / 40.0)
