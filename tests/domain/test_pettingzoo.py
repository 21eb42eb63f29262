"""The PettingZoo view passes the library's own API test and agrees with the batched domain."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test

from egr_gp.domain.env import RoverEnv
from egr_gp.domain.pettingzoo_env import RoverParallelEnv


@pytest.mark.parametrize("reward", ["global", "increment"])
def test_parallel_api(reward):
    parallel_api_test(RoverParallelEnv(episode_length=25, reward=reward), num_cycles=60)


def test_agrees_with_batched_env_and_increments_sum_to_objective():
    pz = RoverParallelEnv(episode_length=15, reward="increment", n_rovers=4)
    batched = RoverEnv(batch_size=1, episode_length=15, n_rovers=4)
    obs, _ = pz.reset(seed=3)
    obs_b = batched.reset(seed=3)
    assert pz.agents == ["rover_0", "rover_1", "rover_2", "rover_3"]
    np.testing.assert_allclose(np.stack([obs[a] for a in pz.agents]), obs_b[0].numpy())
    rng = np.random.default_rng(0)
    total = 0.0
    while pz.agents:
        acts = {a: rng.uniform(-1, 1, size=2).astype(np.float32) for a in pz.agents}
        obs, rew, term, trunc, info = pz.step(acts)
        out = batched.step(torch.from_numpy(np.stack([acts[f"rover_{i}"] for i in range(4)]))[None])
        np.testing.assert_allclose(
            np.stack([obs[f"rover_{i}"] for i in range(4)]), out.obs[0].numpy()
        )
        assert len(set(rew.values())) == 1
        total += rew["rover_0"]
    assert all(trunc.values()) and not any(term.values())
    assert total == pytest.approx(float(out.objective[0]), abs=1e-5)
    assert pz.state().shape == (8,)


def test_bad_reward_kind_and_unknown_agent():
    with pytest.raises(ValueError, match="reward must be one of"):
        RoverParallelEnv(reward="shaped")
    pz = RoverParallelEnv(episode_length=3)
    pz.reset(seed=0)
    with pytest.raises(ValueError, match="unknown or finished agents"):
        pz.step({"rover_99": np.zeros(2)})


def test_rgb_array_render_draws_the_world_and_the_trajectory():
    pz = RoverParallelEnv(episode_length=5, render_mode="rgb_array", n_rovers=3)
    pz.reset(seed=1)
    first = pz.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape[0] > 100 and first.std() > 0  # a picture, not a blank canvas
    for _ in range(3):
        pz.step({a: np.ones(2, dtype=np.float32) for a in pz.agents})
    later = pz.render()
    assert later.shape == first.shape and not np.array_equal(later, first)  # rovers moved
    assert RoverParallelEnv(n_rovers=3).render() is None  # no render mode, no picture
    with pytest.raises(ValueError, match="render_mode must be None or one of"):
        RoverParallelEnv(render_mode="human")
    parallel_api_test(RoverParallelEnv(episode_length=10, render_mode="rgb_array"), num_cycles=20)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 1e300])
def test_a_non_finite_action_is_refused_at_its_step_naming_the_agent(bad):
    pz = RoverParallelEnv(episode_length=50, n_rovers=3)
    obs, _ = pz.reset(seed=0)
    pz.step({a: np.zeros(2, dtype=np.float32) for a in pz.agents})  # a good first step
    before = pz.state()
    with pytest.raises(ValueError, match=r"action of rover_2 must be finite"):
        pz.step({"rover_0": np.zeros(2), "rover_2": np.array([0.5, bad])})
    np.testing.assert_array_equal(pz.state(), before)  # nothing moved, nothing turned NaN
    assert pz.env.t == 1 and pz.agents  # the episode goes on with good actions
    obs, *_ = pz.step({a: np.zeros(2, dtype=np.float32) for a in pz.agents})
    assert all(np.isfinite(o).all() for o in obs.values())


def test_an_action_of_the_wrong_size_is_refused_naming_the_agent():
    pz = RoverParallelEnv(episode_length=5, n_rovers=2)
    pz.reset(seed=0)
    with pytest.raises(ValueError, match=r"action of rover_1 must be 2 numbers"):
        pz.step({"rover_1": np.zeros(3)})
