# REINFORCE defaults (egr_gp.config.TrainerConfig): 200 iterations of 32 parallel episodes.
iterations: 200
batch_size: 32
