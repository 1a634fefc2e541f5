"""The directional ant expert's policy network, its input layout, and the policy-only checkpoint format.

Input (29) = the ant state without x, y (qpos[2:15] ‖ qvel[0:14], ogbench's own ``online-ant`` observation)
‖ a unit 2-d direction. Output: 8 actions in the ant's actuator order (hip_4, ankle_4, hip_1, ...), which is
the same order in ``online-ant-v0`` and in every ogbench maze, since both load the same ant body.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from mango_loco.partitions import joint_slices

STATE_DIM = 27  # qpos[2:] (13) + qvel (14)
DIR_DIM = 2
OBS_DIM = STATE_DIM + DIR_DIM
ACT_DIM = 8
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
FORMAT = "mango-ant-expert-v1"

# The ant's joints in the expert's input order (qpos then qvel of each), looked up by name in a model.
ANT_JOINTS = ("root", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3", "hip_4", "ankle_4")
ACTUATED_JOINTS = ("hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3")


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy (SAC); the expert acts with the tanh of the mean."""

    def __init__(self, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, hidden: int = 256, layers: int = 2):
        super().__init__()
        dims = [obs_dim] + [hidden] * layers
        body = []
        for i, o in zip(dims[:-1], dims[1:]):
            body += [nn.Linear(i, o), nn.ReLU()]
        self.body = nn.Sequential(*body)
        self.head = nn.Linear(hidden, 2 * act_dim)
        self.act_dim = act_dim

    def forward(self, obs: torch.Tensor):
        mean, log_std = self.head(self.body(obs)).chunk(2, dim=-1)
        # Soft clamp keeps gradients alive at the bounds (as in CleanRL's SAC).
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        return mean, log_std

    def sample(self, obs: torch.Tensor):
        """Reparameterized action in [-1, 1] and its log-probability (tanh change of variables)."""
        mean, log_std = self(obs)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        action = torch.tanh(u)
        log_prob = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        log_prob = log_prob - (2 * (np.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)
        return action, log_prob

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self(obs)[0])


def policy_payload(actor: Actor, hidden: int, layers: int, steps: int, config: dict) -> dict:
    """The policy-only checkpoint: weights (float32) and the few numbers needed to rebuild the net."""
    return {
        "format": FORMAT,
        "obs_dim": actor.body[0].in_features,
        "act_dim": ACT_DIM,
        "hidden": hidden,
        "layers": layers,
        "steps": int(steps),
        "config": dict(config),
        "state_dict": {k: v.detach().cpu().float().clone() for k, v in actor.state_dict().items()},
    }


def load_actor(path) -> tuple[Actor, dict]:
    """Rebuild the Actor from a policy checkpoint (or a full training checkpoint, which embeds one)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"ant expert checkpoint {path} not found; train one with `mango expert train` or pass --checkpoint"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError if zipfile.is_zipfile(path) else ():  # a whole torch file, but not weights only
        raise ValueError(f"{path} is not a policy file (a training checkpoint of an older version?); pass the "
                         "policy.pt or best_policy.pt beside it") from None
    except Exception as exc:  # torch raises many types for truncated/garbage files
        raise ValueError(
            f"ant expert checkpoint {path} is unreadable ({type(exc).__name__}); re-export it with `mango expert train`"
        ) from None
    if isinstance(payload, dict) and "policy" in payload:  # full training checkpoint
        payload = payload["policy"]
    if isinstance(payload, dict) and {"agent", "config", "step"} <= set(payload):
        raise ValueError(f"{path} is a `mango train` run's checkpoint (a multi-agent policy), not an ant expert; "
                         "pass a policy.pt of `mango expert train`")
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} checkpoint; re-export it with `mango expert train`")
    actor = Actor(payload["obs_dim"], payload["act_dim"], payload["hidden"], payload["layers"])
    try:
        actor.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not match the recorded architecture ({str(exc).splitlines()[0]})") from None
    actor.eval()
    return actor, payload


def ant_state_index(model) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the expert's 27 state dims in a global ``qpos ‖ qvel`` obs, indices of its 8 outputs in ctrl).

    Resolved by joint name so the same expert drives antmaze (29-d obs) and antsoccer (42-d, ball inside).
    """
    import mujoco  # where a model is in hand, as in mango_loco.partitions (mujoco reads MUJOCO_GL on import)

    sl = joint_slices(model, observes_qvel=True)
    qpos = [sl[("qpos", "root")][2:]] + [sl[("qpos", j)] for j in ANT_JOINTS[1:]]
    qvel = [sl[("qvel", j)] for j in ANT_JOINTS]
    state_index = np.concatenate(qpos + qvel).astype(np.int64)
    actuator_of_joint = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0]): a for a in range(model.nu)
    }
    ctrl_index = np.array([actuator_of_joint[j] for j in ACTUATED_JOINTS], dtype=np.int64)
    return state_index, ctrl_index


class NumpyPolicy:
    """Deterministic expert in numpy: one small MLP forward per call, no torch overhead in simulation loops."""

    def __init__(self, actor: Actor):
        sd = {k: v.detach().cpu().double().numpy() for k, v in actor.state_dict().items()}
        n_body = len([k for k in sd if k.startswith("body.") and k.endswith(".weight")])
        self.layers = [(sd[f"body.{2 * i}.weight"].T, sd[f"body.{2 * i}.bias"]) for i in range(n_body)]
        self.head_w, self.head_b = sd["head.weight"].T, sd["head.bias"]
        self.act_dim = actor.act_dim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        h = np.asarray(obs, dtype=np.float64)
        for w, b in self.layers:
            h = np.maximum(h @ w + b, 0.0)
        return np.tanh((h @ self.head_w + self.head_b)[..., : self.act_dim])
