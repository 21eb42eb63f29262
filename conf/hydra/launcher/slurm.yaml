# Cluster sweeps on SLURM through submitit. Use: egr-train -m hydra/launcher=slurm trainer.seed=0,1,2
# Adjust partition and time to your cluster; each job is one CPU training run.
defaults:
  - submitit_slurm

timeout_min: 240
cpus_per_task: 2
mem_gb: 8
tasks_per_node: 1
nodes: 1
partition: null
