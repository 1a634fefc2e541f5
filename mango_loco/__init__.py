"""Multi-agent locomotion: ogbench ant/point mazes factorized into agents (PettingZoo ParallelEnv)."""

from .dataset_files import load_dataset
from .env import MultiAgentMazeEnv, make_env
from .tasks import LOCO_TASKS, agent_confs

__all__ = ["MultiAgentMazeEnv", "make_env", "load_dataset", "LOCO_TASKS", "agent_confs"]
