"""Goal-conditioned multi-agent batch sampling (OGBench's GCDataset/HGCDataset conventions), vectorized in torch.

The whole dataset lives as tensors on one device (CPU or GPU); sampling draws indices with a dedicated
``torch.Generator`` and gathers, so a training step makes no host<->device copies.

A relabeled goal is always one dataset *index* j: agent i's goal is its local view ``local_obs[i, j]`` and
the global goal is ``obs[j]``, so all agents chase views of the same state.

Image observations (each agent's (H, W, C) camera) stay uint8 here, (A, T, H, W, C) on the device: batches
are uint8 gathers and the encoders turn them into floats. Their global observation is every agent's image
on the channel axis, (H, W, A*C), built per batch from the local ones (no second copy of the dataset).
``augment`` is the random crop (DrQ / OGBench ``p_aug``): one offset per sample, shared by all its keys.

Goal mixtures (``config.GoalMixture``, probabilities ``p_cur + p_traj + p_rand = 1``):
  * current state: j = t (then reward 0, mask 0)
  * same-trajectory future: j = min(t + Geom(1 - discount), end)  or  j ~ Uniform{t+1 .. end}
  * random: j uniform over all dataset states.
"""

from __future__ import annotations

import numpy as np
import torch

from mango_core.multiagent_dataset import MultiAgentDataset, pad_stack

from .config import GoalMixture


def shift_crop(images: torch.Tensor, oy: torch.Tensor, ox: torch.Tensor, pad: int) -> torch.Tensor:
    """Crop (S, B, H, W, C) images from their edge-padded selves at offsets (oy[b], ox[b]) in 0..2*pad.
    Images (S, B, n, H, W, C) (an observation history) crop all n frames of sample b at its offset.

    Edge padding repeats the border pixel, so a padded row index is the clamped original one: a single
    gather, in the images' own dtype."""
    if images.ndim == 6:
        s, b, n = images.shape[:3]
        flat = shift_crop(images.reshape(s, b * n, *images.shape[3:]), oy.repeat_interleave(n), ox.repeat_interleave(n), pad)
        return flat.reshape(images.shape)
    _, b, h, w, _ = images.shape
    rows = (oy[:, None] + torch.arange(h, device=images.device) - pad).clamp_(0, h - 1)  # (B, H)
    cols = (ox[:, None] + torch.arange(w, device=images.device) - pad).clamp_(0, w - 1)  # (B, W)
    sample = torch.arange(b, device=images.device)[:, None, None]
    return images[:, sample, rows[:, :, None], cols[:, None, :]]


class GoalSampler:
    def __init__(self, dataset: MultiAgentDataset, device="cpu", seed: int = 0):
        if len(dataset) < 2 or dataset.valids.sum() == 0:
            raise ValueError(f"dataset {dataset.name} has no transitions (every step is an episode end)")
        self.device = torch.device(device)
        self.num_agents = dataset.num_agents
        as_t = lambda x, dt=torch.float32: torch.as_tensor(np.ascontiguousarray(x), dtype=dt, device=self.device)
        first = dataset.local_observations[0]
        self.pixels = first.ndim == 4
        if self.pixels:
            shapes = {o.shape[1:] for o in dataset.local_observations}
            if len(shapes) != 1 or first.dtype != np.uint8:
                raise ValueError(f"dataset {dataset.name}: image observations must be uint8 of one shape for every "
                                 f"agent, got {sorted(shapes)} {first.dtype}")
            self.local_obs = as_t(np.stack(dataset.local_observations), torch.uint8)  # (A, T, H, W, C)
            self.obs_dims = [int(np.prod(first.shape[1:]))] * self.num_agents
        else:
            local_obs, self.obs_dims = pad_stack([o.reshape(len(o), -1) for o in dataset.local_observations])
            self.local_obs = as_t(local_obs)  # (A, T, d)
        local_act, self.action_dims = pad_stack(dataset.local_actions)
        self.local_actions = as_t(local_act)  # (A, T, a)
        if dataset.observations is None and not self.pixels:
            raise ValueError(f"dataset {dataset.name} has no global observations")
        self.obs = None if dataset.observations is None else as_t(dataset.observations.reshape(len(dataset), -1))
        starts, ends = dataset.episode_bounds()
        self.episode_start = as_t(starts, torch.long)  # (T,) index of the first step of each step's episode
        self.episode_end = as_t(ends, torch.long)  # (T,) index of the last step of each step's episode
        self.valid_idxs = as_t(np.flatnonzero(dataset.valids > 0), torch.long)  # steps with a successor
        self.size = len(dataset)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    @property
    def obs_shape(self) -> tuple:
        return tuple(self.local_obs.shape[2:])

    @property
    def obs_dim(self) -> int:
        return int(np.prod(self.obs_shape))

    @property
    def global_obs_shape(self) -> tuple:
        if self.obs is None:
            h, w, c = self.obs_shape
            return (h, w, self.num_agents * c)
        return (self.obs.shape[-1],)

    @property
    def action_dim(self) -> int:
        return self.local_actions.shape[-1]

    @property
    def global_obs_dim(self) -> int:
        return int(np.prod(self.global_obs_shape))

    # --- index draws -------------------------------------------------------------------------------

    def _rand(self, n):
        return torch.rand(n, generator=self.generator, device=self.device)

    def transition_idxs(self, n: int) -> torch.Tensor:
        """Uniform over steps that have a successor (never an episode's last step)."""
        k = torch.randint(len(self.valid_idxs), (n,), generator=self.generator, device=self.device)
        return self.valid_idxs[k]

    def random_idxs(self, n: int) -> torch.Tensor:
        return torch.randint(self.size, (n,), generator=self.generator, device=self.device)

    def future_idxs(self, idxs, geom: bool, discount: float) -> torch.Tensor:
        """A later state of the same episode: geometric offset >= 1 with success prob 1 - discount
        (truncated at the episode end), or uniform over t+1 .. end."""
        end = self.episode_end[idxs]
        if geom:
            offsets = torch.empty(len(idxs), device=self.device).geometric_(1.0 - discount, generator=self.generator)
            return torch.minimum(idxs + offsets.long(), end)
        u = self._rand(len(idxs))
        first = torch.minimum(idxs + 1, end)
        return torch.round(first * u + end * (1.0 - u)).long()

    def goal_idxs(self, idxs, goals: GoalMixture, discount: float):
        """One relabeled goal index per sample from the current / future / random mixture ``goals``."""
        n = len(idxs)
        traj = self.future_idxs(idxs, goals.geom_sample, discount)
        rand = self.random_idxs(n)
        if goals.p_curgoal >= 1.0:
            return idxs.clone()
        future_or_random = torch.where(self._rand(n) < goals.p_trajgoal / (1.0 - goals.p_curgoal), traj, rand)
        return torch.where(self._rand(n) < goals.p_curgoal, idxs, future_or_random)

    def subgoal_idxs(self, idxs, k: int) -> torch.Tensor:
        """HIQL's low-level target: the state k steps ahead, capped at the episode end."""
        return torch.minimum(idxs + k, self.episode_end[idxs])

    def high_idxs(self, idxs, k: int, goals: GoalMixture, discount: float):
        """HIQL's high-level (goal, target) pair: a future (or, with probability ``goals.p_randomgoal``, random)
        goal and the state k steps toward it. HIQL draws no current-state goals here."""
        if goals.p_curgoal:
            raise ValueError(f"HIQL's high-level goals are future or random states; got p_curgoal {goals.p_curgoal}")
        n = len(idxs)
        traj_goal = self.future_idxs(idxs, goals.geom_sample, discount)
        traj_target = torch.minimum(idxs + k, traj_goal)
        rand_goal = self.random_idxs(n)
        rand_target = self.subgoal_idxs(idxs, k)
        pick = self._rand(n) < goals.p_randomgoal
        return torch.where(pick, rand_goal, traj_goal), torch.where(pick, rand_target, traj_target)

    def window_idxs(self, idxs, before: int, length: int) -> torch.Tensor:
        """(B, length) indices t - before .. t - before + length - 1 of each sample's episode, clamped to the
        episode's first and last step (Diffusion Policy pads a window by repeating its edge steps)."""
        grid = idxs[:, None] - before + torch.arange(length, device=self.device)
        return torch.maximum(torch.minimum(grid, self.episode_end[idxs, None]), self.episode_start[idxs, None])

    # --- gathers -----------------------------------------------------------------------------------

    def local(self, idxs) -> torch.Tensor:
        """Per-agent local observations at ``idxs``: (A, B, *obs_shape); for a (B, n) grid (A, B, n, *obs_shape)."""
        return self.local_obs[:, idxs]

    def actions(self, idxs) -> torch.Tensor:
        return self.local_actions[:, idxs]

    def global_obs(self, idxs) -> torch.Tensor:
        """Global observations at ``idxs``: (B, D), or for images every agent's camera, (B, H, W, A*C)."""
        if self.obs is None:
            x = self.local_obs[:, idxs]  # (A, B, H, W, C)
            a, b, h, w, c = x.shape
            return x.permute(1, 2, 3, 0, 4).reshape(b, h, w, a * c)
        return self.obs[idxs]

    def augment(self, batch: dict, keys, p_aug: float, pad: int = 4) -> dict:
        """With probability ``p_aug`` (one draw per batch, as OGBench), random-crop the images under ``keys``:
        edge-pad by ``pad`` and cut the original size back out at an offset drawn once per sample, so an
        observation, its next observation and its goals move together. Images (S, B, H, W, C) stay uint8."""
        if p_aug <= 0:
            return batch
        if not self.pixels:
            raise ValueError("p_aug (random crop) needs image observations; set p_aug=0 for state vectors")
        if self._rand(1).item() >= p_aug:
            return batch
        b = batch["actions"].shape[1]
        oy, ox = torch.randint(0, 2 * pad + 1, (2, b), generator=self.generator, device=self.device)
        out = dict(batch)
        for k in keys:
            out[k] = shift_crop(batch[k], oy, ox, pad)
        return out

    @staticmethod
    def reward_mask(idxs, goal_idxs):
        """r = 1{g = o} - 1 and mask = 1 - 1{g = o}: reaching the goal ends the (relabeled) episode."""
        success = (idxs == goal_idxs).float()
        return success - 1.0, 1.0 - success

    # --- RNG state for exact resume ----------------------------------------------------------------

    def state_dict(self):
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state):
        self.generator.set_state(state["generator"].cpu())
