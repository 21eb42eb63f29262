# Local parallel sweeps: joblib (loky) workers, one torch thread each (loky sets the thread
# limits of its workers). Use: egr-train -m hydra/launcher=local method=g,egr_sparse trainer.seed=0,1
defaults:
  - joblib

n_jobs: 2
