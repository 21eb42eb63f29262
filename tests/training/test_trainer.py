"""The trainer through its Hydra entry point: every option composes and trains, learning happens,
runs are deterministic and resumable after SIGKILL, bad configs stop with a clear line."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from egr_gp.domain.env import RoverEnv
from egr_gp.training import cli
from egr_gp.training.config import Config, validate_config

TINY = [
    "experiment=none",
    "env.n_rovers=4",
    "env.episode_length=8",
    "env.layout.n_pois=4",
    "trainer.iterations=2",
    "trainer.batch_size=4",
    "trainer.progress=false",
]
GP = ["model.fit_every=1"]  # for the methods with a GP
SMALL = {"egr_sparse": [*GP, "model.n_inducing=16"], "egr_exact": GP}
METHODS = ["g", "d", "dpp", "nn", "egr_sparse", "egr_exact", "egr_local", "egr_team_botorch"]


def _compose(overrides):
    with initialize_config_module("egr_gp.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def _rows(path: Path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _without_time(rows):
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


@pytest.mark.parametrize("env", ["uniform", "concentric", "file"])
@pytest.mark.parametrize("method", METHODS)
def test_every_env_and_method_composes_and_validates(env, method):
    cfg = _compose([f"env={env}", f"method={method}"])
    config = OmegaConf.to_object(cfg)
    assert isinstance(config, Config)
    validate_config(config)
    kind = {"egr_team_botorch": "egr_team"}.get(method, "egr" if "egr" in method else method)
    model = {"egr_exact": "exact", "egr_team_botorch": "team"}.get(method, "sparse")
    assert config.reward.kind == kind
    assert (config.model.kind if config.model else None) == ("egr" in method and model or None)
    assert config.env.layout.kind == env


@pytest.mark.parametrize("method", ["g", "d", "dpp", "nn", "egr_sparse", "egr_exact"])
def test_each_method_trains_end_to_end(tmp_path, method):
    rows = cli.run(_compose([*TINY, f"method={method}", *SMALL.get(method, [])]), tmp_path)
    assert len(rows) == 2
    for name in (
        "metrics.csv",
        "config.yaml",
        "checkpoints/last.pt",
        "eval_trajectory.pt",
        "trajectory.png",
        "learning_curve.png",
    ):
        assert (tmp_path / name).is_file(), name
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    csv_rows = _rows(tmp_path / "metrics.csv")
    assert [int(r["iteration"]) for r in csv_rows] == [0, 1]
    if method.startswith("egr"):
        assert float(csv_rows[-1]["model_n_seen"]) == 2 * 4 * 8
        assert float(csv_rows[-1]["posterior_std_mean"]) > 0
    evaluation = torch.load(tmp_path / "eval_trajectory.pt", weights_only=True)
    assert evaluation["trajectory"].shape == (9, 4, 2)


def test_figures_off_writes_the_data_files_alone_and_the_same_run(tmp_path):
    """trainer.figures=false: no PNGs, the same metrics and evaluation as with them; a run
    resumes with the setting changed (an output setting, not the trajectory's)."""
    args = [*TINY, "method=dpp"]
    cli.run(_compose(args), tmp_path / "with")
    cli.run(_compose([*args, "trainer.figures=false"]), tmp_path / "without")
    assert not list((tmp_path / "without").glob("*.png"))
    assert {p.name for p in (tmp_path / "with").glob("*.png")} == {
        "trajectory.png",
        "learning_curve.png",
    }
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]  # noqa: E731
    assert strip(_rows(tmp_path / "with" / "metrics.csv")) == strip(
        _rows(tmp_path / "without" / "metrics.csv")
    )
    a, b = (
        torch.load(tmp_path / d / "eval_trajectory.pt", weights_only=True)
        for d in ("with", "without")
    )
    assert torch.equal(a["trajectory"], b["trajectory"]) and a["objective"] == b["objective"]
    more = [*args, "trainer.iterations=3", "resume=auto"]
    cli.run(_compose([*more, "trainer.figures=false"]), tmp_path / "with")
    assert [int(r["iteration"]) for r in _rows(tmp_path / "with" / "metrics.csv")] == [0, 1, 2]
    assert not list((tmp_path / "with").glob("*.png"))  # the 2-iteration figures are stale


def test_figures_go_to_each_seeds_directory_and_leave_it_when_turned_off(tmp_path):
    """On the seed axis each seed's directory gets its own figures (none at the batch's root),
    and a longer run with figures off removes each seed's; a finished run is left as it is."""
    args = [*TINY, "method=dpp", "trainer.seed=4", "trainer.seed_batch=2"]
    cli.run(_compose(args), tmp_path)
    names = {"trajectory.png", "learning_curve.png"}
    assert not list(tmp_path.glob("*.png"))
    for seed in ("seed4", "seed5"):
        assert {p.name for p in (tmp_path / seed).glob("*.png")} == names
    cli.run(_compose([*args, "trainer.figures=false", "resume=auto"]), tmp_path)  # finished
    assert {p.name for p in (tmp_path / "seed4").glob("*.png")} == names
    cli.run(
        _compose([*args, "trainer.figures=false", "trainer.iterations=3", "resume=auto"]), tmp_path
    )
    for seed in ("seed4", "seed5"):
        assert not list((tmp_path / seed).glob("*.png"))
        assert (tmp_path / seed / "eval_trajectory.pt").is_file()


def test_increment_timing_matches_the_episode_objective(tmp_path):
    """With method=g and increment timing, each episode's summed rewards equal its objective."""
    from egr_gp.training.trainer import Trainer

    config = OmegaConf.to_object(_compose([*TINY, "method=g", "reward.timing=increment"]))
    trainer = Trainer(config, tmp_path)
    batch = trainer.rollout()
    cf = trainer.source(batch.rollout, minus=False, plus=False)
    shaped = trainer.rule.shape(cf, trainer.n, 0.0).reward
    torch.testing.assert_close(shaped[..., 0].sum(1), batch.objective, atol=1e-5, rtol=1e-5)


@pytest.mark.slow
def test_learning_beats_the_random_policy(tmp_path):
    overrides = [
        "experiment=none",
        "env.n_rovers=3",
        "env.episode_length=20",
        "env.layout.n_pois=4",
        "env.layout.coupling=1",
        "env.layout.radius_range=[3.0,3.0]",
        "method=g",
        "trainer.iterations=60",
        "trainer.batch_size=32",
        "trainer.lr=0.01",
        "trainer.progress=false",
    ]
    cfg = _compose(overrides)
    config = OmegaConf.to_object(cfg)
    # the random level: uniform actions in the same seeded world, 256 episodes
    env = RoverEnv(config.env, batch_size=256)
    env.reset(seed=config.trainer.seed)
    gen = torch.Generator().manual_seed(123)
    while not env.step(2 * torch.rand(256, 3, 2, generator=gen) - 1).done.all():
        pass
    random_level = env.episode_objective().mean().item()
    rows = cli.run(cfg, tmp_path)
    trained = sum(r["objective_mean"] for r in rows[-5:]) / 5
    assert trained > 1.5 * random_level, (trained, random_level)


def test_same_seed_same_metrics(tmp_path):
    cfg = _compose([*TINY, "method=egr_sparse", *GP, "trainer.iterations=3"])
    cli.run(cfg, tmp_path / "a")
    cli.run(cfg, tmp_path / "b")
    assert _without_time(_rows(tmp_path / "a" / "metrics.csv")) == _without_time(
        _rows(tmp_path / "b" / "metrics.csv")
    )
    other = _compose([*TINY, "method=egr_sparse", *GP, "trainer.iterations=3", "trainer.seed=1"])
    cli.run(other, tmp_path / "c")
    assert _without_time(_rows(tmp_path / "a" / "metrics.csv")) != _without_time(
        _rows(tmp_path / "c" / "metrics.csv")
    )


RESUMABLE = [
    "experiment=none",
    "env.n_rovers=6",
    "env.episode_length=30",
    "env.layout.n_pois=6",
    "trainer.batch_size=32",
    "trainer.iterations=10",
    "trainer.checkpoint_every=3",
    "trainer.progress=false",
    "trainer.threads=1",
    "method=egr_sparse",
    "model.n_inducing=32",
    "model.fit_every=2",
]


def _egr_train(*args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "egr_gp.training.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


@pytest.mark.slow
def test_resume_after_sigkill_reaches_the_uninterrupted_metrics(tmp_path):
    full, killed = tmp_path / "full", tmp_path / "killed"
    ref = _egr_train(*RESUMABLE, f"hydra.run.dir={full}")
    proc = _egr_train(*RESUMABLE, f"hydra.run.dir={killed}")
    ckpt, deadline = killed / "checkpoints" / "last.pt", time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if (
            ckpt.exists()
            and (killed / "metrics.csv").exists()
            and len(_rows(killed / "metrics.csv")) >= 4
        ):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    rows_at_kill = len(_rows(killed / "metrics.csv"))
    assert 4 <= rows_at_kill < 10
    resumed = _egr_train(*RESUMABLE, f"hydra.run.dir={killed}", "resume=true")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    assert ref.wait(timeout=300) == 0, ref.stderr.read()
    assert _without_time(_rows(killed / "metrics.csv")) == _without_time(
        _rows(full / "metrics.csv")
    )


def test_corrupt_foreign_and_mismatched_checkpoints_give_clear_errors(tmp_path):
    cfg = _compose([*TINY, "method=g"])
    cli.run(cfg, tmp_path)
    (tmp_path / "finished.json").unlink()  # as if killed after its last checkpoint
    ckpt = tmp_path / "checkpoints" / "last.pt"
    resume = _compose([*TINY, "method=g", "resume=true"])
    from egr_gp.training.trainer import CheckpointError

    other = _compose([*TINY, "method=d", "resume=true"])
    with pytest.raises(CheckpointError, match=r"different config \(fields reward.kind\)"):
        cli.run(other, tmp_path)
    ckpt.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="not a readable egr-gp checkpoint"):
        cli.run(resume, tmp_path)
    torch.save({"weights": torch.zeros(3)}, ckpt)
    with pytest.raises(CheckpointError, match="is not an egr-gp checkpoint"):
        cli.run(resume, tmp_path)
    ckpt.unlink()
    with pytest.raises(CheckpointError, match="no checkpoint to resume"):
        cli.run(resume, tmp_path)


@pytest.mark.parametrize(
    "override, match",
    [
        ("env.layout.coupling=0", "layout.coupling must be >= 1"),
        ("env.layout.radius_range=[-1.0,2.0]", "layout.radius_range"),
        ("env.n_rovers=0", "env.n_rovers must be an integer >= 1"),
        ("reward.alpha=-1", "reward.alpha must be >= 0"),
        ("reward.kind=magic", "reward.kind must be one of"),
        ("model.kernel=linear", "model.kernel must be one of"),
        ("trainer.gamma=1.5", "trainer.gamma must be in"),
        ("trainer.batch_size=0", "trainer.batch_size must be >= 1"),
        (
            "reward.timing=increment",
            "reward.timing must be one of .*instantaneous.* for reward.kind=egr",
        ),
    ],
)
def test_bad_values_stop_before_training(tmp_path, override, match):
    with pytest.raises(ValueError, match=match):
        cli.run(_compose([*TINY, override]), tmp_path)
    assert not (tmp_path / "metrics.csv").exists()


@pytest.mark.slow
def test_bad_config_on_the_command_line_exits_non_zero(tmp_path):
    bad_range = _egr_train("env.layout.coupling=0", f"hydra.run.dir={tmp_path / 'a'}")
    _, err = bad_range.communicate(timeout=120)
    assert bad_range.returncode == 2
    assert err.strip().splitlines()[-1] == "egr-train: error: layout.coupling must be >= 1, got 0"
    bad_type = _egr_train("env.n_rovers=many", f"hydra.run.dir={tmp_path / 'b'}")
    _, err = bad_type.communicate(timeout=120)
    assert bad_type.returncode != 0 and "env.n_rovers" in err
    unknown = _egr_train("trainer.learning_rate=0.1", f"hydra.run.dir={tmp_path / 'c'}")
    _, err = unknown.communicate(timeout=120)
    assert unknown.returncode != 0 and "learning_rate" in err


@pytest.mark.slow
def test_joblib_multirun_writes_two_run_directories(tmp_path):
    proc = _egr_train(
        "-m", "hydra/launcher=local", "method=g,d", *TINY, f"hydra.sweep.dir={tmp_path}"
    )
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    runs = sorted(p.parent for p in tmp_path.glob("*/metrics.csv"))
    assert [p.name for p in runs] == ["0_g_seed0", "1_d_seed0"]
    for run in runs:
        assert len(_rows(run / "metrics.csv")) == 2


def test_experiment_presets_do_not_override_the_method_choice():
    for method, kind in (("g", "g"), ("dpp", "dpp"), ("egr_sparse", "egr")):
        config = OmegaConf.to_object(_compose([f"method={method}", "experiment=demo"]))
        assert config.reward.kind == kind and config.env.n_rovers == 6


@pytest.mark.slow
def test_the_run_logs_through_logging_and_writes_tensorboard_hparams(tmp_path):
    run = tmp_path / "run"
    proc = _egr_train(*TINY, *GP, "trainer.checkpoint_every=1", f"hydra.run.dir={run}")
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    text = (run / "cli.log").read_text()  # Hydra's job log receives the trainer's records
    assert f"run {run}: reward=egr (sparse GP)" in text
    assert "reward model refit" in text  # model.fit_every=1
    assert "iteration 1: checkpoint" in text and f"run {run} done: 2 iterations" in text
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    content = acc.PluginTagToContent("hparams")["_hparams_/session_start_info"]
    hparams = plugin_data_pb2.HParamsPluginData.FromString(content).session_start_info.hparams
    assert hparams["reward.kind"].string_value == "egr"
    assert hparams["trainer.batch_size"].number_value == 4
    scalars = acc.Tags()["scalars"]
    assert "hparam/final_objective" in scalars and "charts/objective_mean" in scalars
