"""The evaluation adapter: a trained agent as ``act(observations, goals) -> actions`` (dicts keyed by agent)."""

from __future__ import annotations

import numpy as np
import torch


class AgentPolicy:
    def __init__(self, agent, agent_names, obs_dims, action_dims, temperature: float = 0.0, seed: int = 0):
        self.agent = agent.eval()
        self.names = list(agent_names)
        self.obs_dims, self.action_dims = list(obs_dims), list(action_dims)
        self.temperature = temperature
        self.device = next(agent.parameters()).device
        self.width = agent.spec.obs_dim
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def _stack(self, per_agent: dict) -> torch.Tensor:
        x = np.zeros((len(self.names), 1, self.width), dtype=np.float32)  # zero-pad like the sampler
        for i, name in enumerate(self.names):
            v = np.asarray(per_agent[name], dtype=np.float32).reshape(-1)
            x[i, 0, : v.shape[0]] = v
        return torch.from_numpy(x).to(self.device)

    def act(self, observations: dict, goals: dict) -> dict:
        with torch.no_grad():
            a = self.agent.act(self._stack(observations), self._stack(goals), self.temperature, self.generator)
        a = a[:, 0].cpu().numpy().astype(np.float64)
        return {name: a[i, : self.action_dims[i]] for i, name in enumerate(self.names)}
