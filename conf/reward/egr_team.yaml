# EGR with a team model: Algorithm 1 with optimism (eq. 12) on the counterfactuals of one
# additive team GP (model=team), fitted centrally and used by every rover: G_hat(z_-i) drops the
# rover's term and recounts its neighbours, z_+n adds n terms at its place; anchored at the
# observed G(z) (reward.anchored). The features must give team states (position_count,
# poi_relative).
kind: egr_team
