"""MangoBench: multi-agent goal-conditioned offline RL benchmark."""

__version__ = "0.1.0"
