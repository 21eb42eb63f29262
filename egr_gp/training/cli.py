"""``egr-train``: the Hydra entry point of the trainer.

    egr-train                                   # EGR (sparse GP) on the paper's uniform world
    egr-train reward=dpp env=concentric         # D++ with the functional form, concentric rings
    egr-train -m reward=g,d,dpp,nn,egr trainer.seed=0,1 hydra/launcher=local   # joblib sweep
    egr-train resume=outputs/2026-12-14/10-00-00                              # continue a run
    egr-train -m ... hydra.sweep.dir=multirun/x resume=auto   # rerun a sweep: finish what is left

The configuration ships inside the package (``egr_gp.conf``, the repository's ``conf/``), so the
installed command finds it from any directory. A bad value stops before training with one line
naming the field and exit status 2.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from egr_gp.training.config import (  # importing it registers the schemas
    RENAMED_KEYS,
    Config,
    validate_config,
)


def run(cfg: DictConfig, out_dir: str | Path) -> list[dict]:
    """Validate ``cfg`` and train in ``out_dir`` (resuming if asked); returns the metric rows."""
    from egr_gp.training.trainer import Trainer

    config: Config = OmegaConf.to_object(cfg)
    validate_config(config)
    out_dir = Path(out_dir)
    flag = config.resume.lower() if isinstance(config.resume, str) else config.resume
    if isinstance(flag, str) and flag not in ("true", "false", "auto"):
        out_dir = Path(config.resume)
    checkpoint = out_dir / "checkpoints" / "last.pt"
    # auto: continue where a checkpoint exists (an interrupted sweep), else start afresh
    resume = flag not in (False, "false", "auto") or (flag == "auto" and checkpoint.exists())
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    trainer = Trainer(config, out_dir)
    if resume:
        trainer.load_checkpoint(checkpoint)
    return trainer.run()


def renamed_keys_in(overrides: list[str]) -> list[str]:
    """Messages for command-line overrides that use a key renamed in :data:`RENAMED_KEYS`."""
    out = []
    for item in overrides:
        key = item.split("=", 1)[0].lstrip("+~")
        if key in RENAMED_KEYS:
            out.append(f"{key} was renamed {RENAMED_KEYS[key]}: use {RENAMED_KEYS[key]}=...")
    return out


@hydra.main(config_path="pkg://egr_gp.conf", config_name="config", version_base="1.3")
def _main(cfg: DictConfig) -> None:
    from egr_gp.training.trainer import CheckpointError

    try:
        run(cfg, HydraConfig.get().runtime.output_dir)
    except (ValueError, CheckpointError) as e:
        print(f"egr-train: error: {e}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    for message in renamed_keys_in(sys.argv[1:]):
        print(f"egr-train: error: {message}", file=sys.stderr)
        sys.exit(2)
    _main()


if __name__ == "__main__":
    main()
