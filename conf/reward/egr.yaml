# EGR: Algorithm 1 on a GP reward model (model group), optimism alpha * clip(std, 0.4, 1.2).
kind: egr
alpha: 1.0
std_transform: clip
std_range: [0.4, 1.2]
