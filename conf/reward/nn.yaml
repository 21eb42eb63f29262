# The neural-network approximation baseline through Algorithm 1 (mean only: no optimism).
kind: nn
