# EGR: Algorithm 1 on a GP reward model (model group), optimism alpha * clip(std, 0.4, 1.2)
# (RewardConfig's defaults).
kind: egr
