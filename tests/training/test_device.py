"""trainer.device: every tensor, generator and model on the configured device; a device the
machine lacks stops the run with one line. (CPU only here: the plumbing is what is tested.)"""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv
from egr_gp.shaping import Rollout, TrueCounterfactuals
from egr_gp.shaping.counterfactuals import GroupedCounterfactuals
from egr_gp.training.config import validate_device
from egr_gp.training.policies import PolicyEnsemble
from egr_gp.training.trainer import Trainer

TINY = [
    "experiment=none",
    "method=egr_sparse",
    "env.n_rovers=3",
    "env.episode_length=4",
    "env.layout.n_pois=3",
    "trainer.iterations=2",
    "trainer.batch_size=2",
    "trainer.progress=false",
    "trainer.figures=false",
    "trainer.posterior_maps=[0,1]",
    "trainer.map_resolution=4",
    "model.n_inducing=8",
    "model.fit_every=1",
]


@pytest.mark.parametrize("batch", [1, 64])  # the op-lean and the memory-bound layouts
def test_the_domain_policies_and_functional_form_pass_their_device_everywhere(batch):
    """With the default device set to "meta", any tensor made without an explicit device lands
    there and mixing it with the CPU ones fails: so this runs only if every tensor of the env,
    the policies and the true counterfactuals is made on the device it is given."""
    with torch.device("meta"):
        env = RoverEnv(batch_size=batch, n_rovers=4, episode_length=5, device="cpu")
        obs = env.reset(seed=0)
        policy = PolicyEnsemble(4, generator=torch.Generator(device="cpu"), device="cpu")
        sampler = torch.Generator(device="cpu").manual_seed(1)
        for _ in range(5):
            actions, _, _ = policy.sample(obs, sampler)
            out = env.step(actions)
            obs = out.obs
        rollout = Rollout(env.trajectory, obs, out.reward, env.layout)
        cf = TrueCounterfactuals(max_partners=3)(rollout)
    for t in (out.obs, out.reward, out.objective, cf.g, cf.g_minus, cf.g_plus):
        assert t.device.type == "cpu"


def test_the_seed_axis_passes_its_device_everywhere():
    """The same under "meta" for the seed axis: grouped worlds (one layout generator each), the
    stacked policies of two seeds with one sampler each, and the grouped functional form."""
    with torch.device("meta"):
        env = RoverEnv(batch_size=6, n_rovers=4, episode_length=5, device="cpu", groups=2)
        obs = env.reset(seed=[3, 4])
        gens = [torch.Generator(device="cpu").manual_seed(k) for k in (4, 5)]
        policy = PolicyEnsemble(4, generator=gens, device="cpu")
        samplers = [torch.Generator(device="cpu").manual_seed(k) for k in (5, 6)]
        for _ in range(5):
            actions, log_prob, _ = policy.sample(obs, samplers)
            out = env.step(actions)
            obs = out.obs
        rollout = Rollout(env.trajectory, obs, out.reward, env.layout)
        source = GroupedCounterfactuals([TrueCounterfactuals(max_partners=3)] * 2)
        cf = source(rollout)
    for t in (out.obs, log_prob, cf.g, cf.g_minus, cf.g_plus, policy.group(1).log_std):
        assert t.device.type == "cpu"
    assert cf.g_plus.shape == (6, 5, 4, 3)


def test_a_cpu_run_keeps_every_tensor_on_the_cpu(tmp_path):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose("config", overrides=[*TINY, "trainer.device=cpu"])
    trainer = Trainer(OmegaConf.to_object(cfg), tmp_path)
    rows = trainer.run()
    assert len(rows) == 2
    model = trainer.model
    tensors = [
        *trainer.policy.parameters(),
        trainer.env.trajectory,
        trainer.env.pois,
        model.S,
        model.r,
        model.inducing,
        model.memory.x,
        *model.gp.parameters(),
    ]
    assert {t.device for t in tensors} == {torch.device("cpu")}
    assert trainer.sampler.device == model.memory.generator.device == torch.device("cpu")
    saved = torch.load(tmp_path / "eval_trajectory.pt", weights_only=True)
    assert saved["trajectory"].device.type == "cpu"


def test_a_cpu_run_of_the_seed_axis_keeps_every_seeds_model_on_the_cpu(tmp_path):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        cfg = compose("config", overrides=[*TINY, "trainer.device=cpu", "trainer.seed_batch=2"])
    trainer = Trainer(OmegaConf.to_object(cfg), tmp_path)
    trainer.run()
    assert len(trainer.models) == 2 and trainer.models[0] is not trainer.models[1]
    tensors = [*trainer.policy.parameters(), trainer.env.trajectory]
    for model in trainer.models:
        tensors += [model.S, model.r, model.inducing, model.memory.x, *model.gp.parameters()]
    assert {t.device for t in tensors} == {torch.device("cpu")}
    assert {g.device for g in trainer.samplers} == {torch.device("cpu")}
    for seed in (0, 1):
        saved = torch.load(tmp_path / f"seed{seed}" / "eval_trajectory.pt", weights_only=True)
        assert saved["trajectory"].device.type == "cpu"
        assert (tmp_path / f"seed{seed}" / "posterior_maps.pt").is_file()


@pytest.mark.parametrize("spec", ["gpu", "xla", "cuda:x"])
def test_devices_that_are_not_devices_are_named(spec):
    with pytest.raises(ValueError, match="trainer.device"):
        validate_device(spec)


@pytest.mark.slow
def test_a_cuda_device_stops_on_a_machine_without_one_and_trains_where_there_is(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "egr_gp.training.cli",
            *TINY,
            "trainer.device=cuda",
            "trainer.figures=true",  # the figures drawn from a device's tensors too
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if torch.cuda.is_available():
        assert proc.returncode == 0, proc.stderr
        assert (tmp_path / "run" / "metrics.csv").is_file()
    else:
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr
        assert "trainer.device=cuda: this machine has no CUDA device" in lines[0]
        assert not (tmp_path / "run" / "metrics.csv").exists()
