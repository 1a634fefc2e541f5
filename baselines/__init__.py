"""Goal-conditioned multi-agent offline RL baselines in torch (one file per algorithm)."""
