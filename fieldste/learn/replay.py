"""Replay buffer (numpy ring buffer) and the minibatch it samples; no torch here.

It stores (s_t, a_t, r^e_t, s_{t+1}, terminated_t): the extrinsic reward only. The intrinsic reward of eq. 17 is
never stored; it is recomputed on each sampled minibatch with the current forward network (Section III-D).
``truncated`` is not stored either: a truncated transition bootstraps like any other, with s_{t+1} the final
observation of the episode (not the first of the next one).
"""

from __future__ import annotations

from typing import Dict, NamedTuple

import numpy as np


class Batch(NamedTuple):
    """A minibatch: ``obs (N, F)``, ``action (N, A)``, ``reward (N,)`` extrinsic, ``next_obs (N, F)``,
    ``terminated (N,)`` as float (1.0 cuts the bootstrap)."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray


class ReplayBuffer:
    """A fixed-capacity FIFO of transitions; :meth:`sample` draws uniformly with an explicit Generator."""

    def __init__(self, capacity: int, obs_size: int, action_dim: int):
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_size), np.float32)
        self.next_obs = np.zeros((capacity, obs_size), np.float32)
        self.action = np.zeros((capacity, action_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.ptr = 0
        self.size = 0
        self.added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        """Append ``n`` transitions (arrays with a leading dimension n); the oldest are overwritten when full."""
        obs = np.asarray(obs, np.float32)
        n = obs.shape[0]
        if n > self.capacity:  # only the newest ``capacity`` survive anyway
            s = slice(n - self.capacity, n)
            return self.add(obs[s], np.asarray(action)[s], np.asarray(reward)[s], np.asarray(next_obs)[s],
                            np.asarray(terminated)[s])
        idx = (self.ptr + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.action[idx] = np.asarray(action, np.float32).reshape(n, -1)
        self.reward[idx] = reward
        self.next_obs[idx] = next_obs
        self.terminated[idx] = np.asarray(terminated, np.float32)
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))
        self.added += int(n)

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        """``n`` transitions drawn uniformly: :meth:`take` of :meth:`indices`."""
        return self.take(self.indices(n, rng))

    def indices(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """The rows of a uniform minibatch of ``n`` (the random draw of :meth:`sample`)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return rng.integers(0, self.size, size=n)

    def take(self, idx: np.ndarray) -> Batch:
        """The transitions at rows ``idx`` (copies)."""
        return Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx], self.terminated[idx])

    # ------------------------------------------------------------------------------------------ checkpoints
    def state_dict(self) -> Dict[str, object]:
        """The filled part only (a young buffer checkpoints small)."""
        n = self.size
        return {"capacity": self.capacity, "ptr": self.ptr, "size": n, "added": self.added,
                "obs": self.obs[:n].copy(), "next_obs": self.next_obs[:n].copy(), "action": self.action[:n].copy(),
                "reward": self.reward[:n].copy(), "terminated": self.terminated[:n].copy()}

    def load_state_dict(self, state: Dict[str, object]) -> None:
        n = int(state["size"])
        if int(state["capacity"]) != self.capacity or state["obs"].shape[1:] != self.obs.shape[1:] \
                or state["action"].shape[1:] != self.action.shape[1:]:
            raise ValueError(f"replay buffer shape mismatch: checkpoint has capacity {state['capacity']}, obs "
                             f"{state['obs'].shape[1:]}, action {state['action'].shape[1:]}; expected "
                             f"{self.capacity}, {self.obs.shape[1:]}, {self.action.shape[1:]}")
        for k in ("obs", "next_obs", "action", "reward", "terminated"):
            getattr(self, k)[:n] = state[k]
        self.ptr, self.size, self.added = int(state["ptr"]), n, int(state["added"])
