"""The regulator law (5) as the physics backends evaluate it at each of their steps."""

import numpy as np

from safetrack.regulator import clipped_law_on_decay, regulator_law


def test_the_clipped_law_on_the_flow_is_the_law_then_clipped_bit_for_bit():
    rng = np.random.default_rng(3)
    for _ in range(500):
        K, feedforward = rng.normal(size=(3, 6)), rng.normal(size=(3, 3))
        x, g_bar, offset = rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
        decay, limit = float(rng.uniform()), float(rng.uniform(0.1, 3.0))
        expected = np.clip(regulator_law(K, feedforward, x, g_bar + offset * decay), -limit, limit)
        got = clipped_law_on_decay(K, feedforward, x, g_bar, offset, decay, limit)
        np.testing.assert_array_equal(got, expected)
    # A hand case: K = 0, feedforward = I, ḡ = 0, g − ḡ = (4, −4, 0.5) halfway decayed: (2, −2,
    # 0.25), clipped to ±1.
    got = clipped_law_on_decay(
        np.zeros((3, 6)), np.eye(3), np.zeros(6), np.zeros(3), np.array([4.0, -4.0, 0.5]), 0.5, 1.0
    )
    np.testing.assert_array_equal(got, [1.0, -1.0, 0.25])
