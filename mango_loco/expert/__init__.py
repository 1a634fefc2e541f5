"""The learned directional ant expert: ``controller(global_obs, direction) -> 8-d action``.

``load_expert()`` loads the committed checkpoint ``assets/ant_expert.pt``; ``mango expert train`` makes new ones.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mango_loco.tasks import make_ogbench

# .policy is imported inside the functions that load a checkpoint: it imports torch (10-13 s, measured on a
# loaded 2-core machine), and this package is read for its paths and expert_available() by the oracle and datagen

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "assets" / "ant_expert.pt"


class ExpertController:
    """Deterministic (mean) action of the expert for a global maze/soccer observation and a 2-d direction."""

    def __init__(self, policy, state_index: np.ndarray | None, ctrl_index: np.ndarray | None, info: dict):
        self.policy = policy
        self.state_index = state_index
        self.ctrl_index = ctrl_index
        self.info = info
        self._layouts: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _layout(self, obs_dim: int):
        if self.state_index is not None:
            return self.state_index, self.ctrl_index
        if obs_dim not in self._layouts:
            self._layouts[obs_dim] = default_layout(obs_dim)
        return self._layouts[obs_dim]

    def __call__(self, global_obs, direction) -> np.ndarray:
        global_obs = np.asarray(global_obs, dtype=np.float64)
        direction = np.asarray(direction, dtype=np.float64)
        state_index, ctrl_index = self._layout(global_obs.shape[-1])
        out = self.policy(np.concatenate([global_obs[..., state_index], direction], axis=-1))
        action = np.empty_like(out)
        action[..., ctrl_index] = out  # expert output order -> the model's actuator order
        return action


def default_layout(obs_dim: int):
    """Expert input/output indices for ogbench's antmaze (29-d) or antsoccer (42-d) obs, resolved from its model."""

    from .policy import ant_state_index

    env_id = {29: "antmaze-medium-v0", 42: "antsoccer-arena-v0"}.get(obs_dim)
    if env_id is None:
        raise ValueError(
            f"global obs of dim {obs_dim} is neither antmaze (29) nor antsoccer (42); pass model= to load_expert"
        )
    env = make_ogbench(env_id)
    try:
        return ant_state_index(env.unwrapped.model)
    finally:
        env.close()


def load_expert(path=None, model=None) -> ExpertController:
    """Load an expert checkpoint (default: the committed ``assets/ant_expert.pt``).

    With ``model`` (a MuJoCo model of the maze), the ant's joints are looked up in it by name; without, the
    layout is resolved once per observation size from ogbench's antmaze/antsoccer model.
    """
    from .policy import NumpyPolicy, ant_state_index, load_actor

    from .policy import OBS_DIM

    actor, payload = load_actor(DEFAULT_CHECKPOINT if path is None else path)
    if payload["obs_dim"] != OBS_DIM:
        raise ValueError(f"{path or DEFAULT_CHECKPOINT} is a {payload['obs_dim']}-input policy, not the {OBS_DIM}-input "
                         "walking expert (a dribbler? load it with mango_loco.expert.learned_dribbler.load_dribbler)")
    state_index, ctrl_index = ant_state_index(model) if model is not None else (None, None)
    info = {k: payload[k] for k in ("steps", "hidden", "layers", "config")}
    return ExpertController(NumpyPolicy(actor), state_index, ctrl_index, info)


def expert_available(path=None) -> bool:
    return Path(DEFAULT_CHECKPOINT if path is None else path).is_file()
