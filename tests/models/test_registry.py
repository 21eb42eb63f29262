"""The model registries: per-rover models and team models, each added by one call."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch

from egr_gp.models import (
    REWARD_MODELS,
    TEAM_MODELS,
    ExactGPConfig,
    ExactGPRewardModel,
    RewardModel,
    SparseGPConfig,
    SparseGPRewardModel,
    TeamGPConfig,
    TeamGPRewardModel,
    model_kinds,
    model_spec,
    register_reward_model,
    register_team_model,
)


@dataclass
class ConstantConfig:
    kind: str = "test_constant"
    value: float = 0.5


class ConstantModel(RewardModel):
    """Predicts the mean of every G seen, std 0: the smallest model the contract allows."""

    kind = "test_constant"
    state_keys = ("total", "n_seen")
    has_uncertainty = False

    def __init__(self, n_agents, dim, config=None, *, seed=0, device="cpu"):
        super().__init__(n_agents, dim, device, seed=seed)
        self.config = config or ConstantConfig()
        self.total = torch.zeros(n_agents, dtype=torch.float64)

    def observe(self, x, y):
        x, y = self._check_xy(x, y)
        self.total += y.sum(1)
        self.n_seen += y.shape[1]

    def fit(self):
        self.n_fits += 1

    def predict(self, x):
        x = self._check_x(x)
        mean = self.total / self.n_seen if self.n_seen else torch.full_like(self.total, 0.5)
        return mean[:, None].expand(x.shape[:2]), torch.zeros(x.shape[:2], dtype=torch.float64)

    def state_dict(self):
        return {"total": self.total.clone(), "n_seen": self.n_seen}

    def load_state_dict(self, state):
        self._check_state(state)
        self.total, self.n_seen = state["total"].clone(), int(state["n_seen"])


@pytest.fixture
def constant():
    spec = register_reward_model("test_constant", config=ConstantConfig, model=ConstantModel)
    yield spec
    del REWARD_MODELS["test_constant"]


def test_the_shipped_models_are_in_their_registries():
    assert {k: (s.config, s.model) for k, s in REWARD_MODELS.items() if "test" not in k} == {
        "exact": (ExactGPConfig, ExactGPRewardModel),
        "sparse": (SparseGPConfig, SparseGPRewardModel),
    }
    assert {k: (s.config, s.model, s.team) for k, s in TEAM_MODELS.items()} == {
        "team": (TeamGPConfig, TeamGPRewardModel, True)
    }
    # the per-rover registry holds RewardModels only; the team GP is none
    assert all(issubclass(s.model, RewardModel) for s in REWARD_MODELS.values())
    assert not issubclass(TeamGPRewardModel, RewardModel)
    assert model_kinds()[:2] == ("exact", "sparse") and model_kinds()[-1] == "team"


def test_a_registered_model_is_looked_up_and_keeps_the_contract(constant):
    assert model_spec("test_constant") is constant and not constant.team
    model = constant.model(3, 2, constant.config(), seed=7)
    assert (model.n_agents, model.dim, model.seed) == (3, 2, 7)
    model.observe(torch.zeros(3, 4, 2), torch.tensor([[1.0, 2.0, 3.0, 6.0]] * 3))
    mean, std = model.predict(torch.zeros(3, 5, 2))
    assert mean.shape == (3, 5) and bool((mean == 3.0).all()) and bool((std == 0).all())


def test_another_kinds_state_is_named_by_its_declared_keys(constant):
    """Each class declares its own ``state_keys``: a shipped model refuses a user model's state
    by the user model's kind, and the other way round."""
    mine = ConstantModel(2, 3)
    exact = ExactGPRewardModel(2, 3, ExactGPConfig(fit_every=0))
    exact.observe(torch.rand(2, 4, 3, dtype=torch.float64), torch.rand(2, 4, dtype=torch.float64))
    with pytest.raises(ValueError, match="is a test_constant reward model's, not a exact one's"):
        exact.load_state_dict(mine.state_dict())
    with pytest.raises(ValueError, match="is a exact reward model's, not a test_constant one's"):
        mine.load_state_dict(exact.state_dict())
    with pytest.raises(
        ValueError, match=r"is no test_constant reward model's: it lacks \['total'\]"
    ):
        mine.load_state_dict({"n_seen": 1})


def test_registration_refuses_what_the_trainer_could_not_build(constant):
    with pytest.raises(ValueError, match="'test_constant' is already registered"):
        register_reward_model("test_constant", config=ConstantConfig, model=ConstantModel)

    @dataclass
    class Team:
        kind: str = "team"

    with pytest.raises(ValueError, match="'team' is already registered"):
        register_reward_model("team", config=Team, model=ConstantModel, replace=True)
    with pytest.raises(TypeError, match="must be a RewardModel subclass.*register_team_model"):
        register_reward_model("test_team", config=ConstantConfig, model=TeamGPRewardModel)
    with pytest.raises(TypeError, match="not a per-rover RewardModel"):
        register_team_model("test_team", config=ConstantConfig, model=ConstantModel)
    with pytest.raises(ValueError, match="needs a field `kind: str = 'test_other'`"):
        register_reward_model("test_other", config=ConstantConfig, model=ConstantModel)
    with pytest.raises(TypeError, match="must be a dataclass"):
        register_reward_model("test_constant", config=dict, model=ConstantModel, replace=True)
    assert model_spec("test_constant").model is ConstantModel  # the failures left it alone
    with pytest.raises(ValueError, match=r"model.kind must be one of \(.*'exact'.*got 'nope'"):
        model_spec("nope")


def test_seeds_are_the_constructors_keyword_not_the_configs():
    """The trainer passes the run's seed as ``seed=``: the same seed gives the same model, another
    seed another draw (the sparse GP's Sobol inducing points, the exact GP's reservoir)."""
    a = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=8), seed=1)
    b = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=8), seed=1)
    c = SparseGPRewardModel(2, 3, SparseGPConfig(n_inducing=8), seed=2)
    assert torch.equal(a.inducing, b.inducing) and not torch.equal(a.inducing, c.inducing)
    sobol = torch.quasirandom.SobolEngine(3, scramble=True, seed=2).draw(8, dtype=torch.float64)
    torch.testing.assert_close(c.inducing[0], sobol)
    team = TeamGPRewardModel(2, 3, TeamGPConfig(n_inducing=8), seed=4)
    again = TeamGPRewardModel(1, 3, TeamGPConfig(n_inducing=8), seed=5, seeds=[5])
    assert [g.initial_seed() for g in team.generators] == [4, 5]
    assert [g.initial_seed() for g in again.generators] == [5]
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        ExactGPRewardModel(2, 3, seed=-1)
