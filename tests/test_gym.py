"""The Gymnasium shield: API conformance, seeding, and no collision under random actions."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from safetrack.gym import ENV_ID, NavigationEnv  # noqa: E402


def test_env_passes_the_gymnasium_checker():
    check_env(NavigationEnv(t_max=5.0), skip_render_check=True)


def test_registered_and_seeded():
    env = gymnasium.make(ENV_ID, t_max=3.0)
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a["scan"], b["scan"])
    assert not np.array_equal(a["scan"], c["scan"])  # another seed, another world
    env.close()


@pytest.mark.parametrize(
    ("seed", "method"), [(0, "moving-governor"), (1, "moving-governor"), (0, "pbf")]
)
def test_random_actions_never_collide(seed, method):
    env = NavigationEnv(kind="polygons", t_max=20.0, method=method)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    decisions, steps = set(), 0
    done = False
    while not done:
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert not info["collision"]
        assert info["true_clearance"] >= 0
        assert info["delta_e"] >= 0
        assert np.isfinite(reward)
        decisions.add(info["decision"])
        steps += 1
        done = terminated or truncated
    # 2000 control periods in 200 agent steps, then the final sample at t_max: truncated, never
    # terminated early.
    assert steps == 201
    assert "tracking" in decisions  # the shield let the robot move, it did not only hold


def test_an_action_means_action_range_metres():
    env = NavigationEnv(action_range=5.0)
    env.reset(seed=0)
    y = env._observation.y[:2].copy()
    np.testing.assert_allclose(env.target_of(np.array([1.0, 0.0])), y + np.array([5.0, 0.0]))
    np.testing.assert_allclose(env.target_of(np.array([-0.2, 0.5])), y + np.array([-1.0, 2.5]))
    # Outside the box it is clipped to it, and nonsense is refused by name.
    np.testing.assert_allclose(env.target_of(np.array([3.0, -7.0])), y + np.array([5.0, -5.0]))
    with pytest.raises(ValueError, match="action: must be 2 finite numbers"):
        env.target_of(np.array([np.nan, 0.0]))


def test_the_registered_spec_limits_an_episode():
    from safetrack.gym import MAX_EPISODE_STEPS

    spec = gymnasium.spec(ENV_ID)
    assert spec.max_episode_steps == MAX_EPISODE_STEPS == 600
    env = gymnasium.make(ENV_ID, max_episode_steps=3, t_max=30.0)
    env.reset(seed=0)
    truncated = [env.step(np.zeros(2, dtype=np.float32))[3] for _ in range(3)]
    assert truncated == [False, False, True]  # the limit, not the world, ended it
    env.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_step_shielded_copies(mode):
    """gymnasium.make_vec, sync and async (separate processes): two seeded copies step in
    parallel, neither collides, and the same seeds give the same scans."""
    envs = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, t_max=3.0)
    obs, _ = envs.reset(seed=[5, 6])
    assert obs["scan"].shape == (2, 90) and not np.array_equal(obs["scan"][0], obs["scan"][1])
    again, _ = envs.reset(seed=[5, 6])
    np.testing.assert_array_equal(obs["scan"], again["scan"])
    for _ in range(5):
        obs, _, _, _, info = envs.step(np.array([[1.0, 0.0], [0.0, 1.0]], dtype=np.float32))
        assert not np.any(info["collision"]) and np.all(info["true_clearance"] >= 0)
    envs.close()
