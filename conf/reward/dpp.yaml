# D++ with the functional form (the paper's upper bound): Algorithm 1 on the true counterfactuals.
kind: dpp
