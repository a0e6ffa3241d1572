"""Prioritized experience replay (Schaul et al. 2016, proportional variant), an option of the replay buffer.

Uniform replay draws every stored transition equally often. Once the policy
flies well, most of the buffer is easy open-space flight and the rare hard
states (a wall between drone and goal, a gap between two trunks) are drawn
seldom. Prioritized replay draws transition i with probability

    P(i) = p_i^alpha / sum_k p_k^alpha,      p_i = |delta_i| + eps,

where delta_i is its TD error at its last replay (a new transition gets the
largest priority seen so far, so it is replayed at least once soon). alpha = 0
is uniform replay. Drawing by P biases the expected gradient; the
importance-sampling weights

    w_i = (N * P(i))^(-beta) / max_j w_j

undo the bias when beta = 1 (N: transitions stored). beta is annealed from
``priority_beta`` to 1 over the run, as in the paper. Here max_j runs over the
batch, not the whole buffer (a common simplification: the weights still only
scale updates down).

The priorities live in a sum tree: a complete binary tree over the leaves
p_i^alpha whose inner nodes hold the sum of their children, so the root is the
total, one draw is a walk from the root (go left if the value is below the left
child's sum, else subtract it and go right) and an update rewrites one path.
Both cost log2(capacity) levels, and here each level is one numpy operation on
the whole batch.
"""

from __future__ import annotations

import numpy as np
import torch

from rl_sar.dqn.replay_buffer import Batch, ReplayBuffer


class SumTree:
    """Leaves ``values[i]`` (i < capacity) and their sums, in one array: node k has children 2k and 2k + 1."""

    def __init__(self, capacity: int) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be > 0, got {capacity}")
        self.capacity = int(capacity)
        self.leaves = 1 << max(0, (self.capacity - 1).bit_length())  # a power of two >= capacity
        self.depth = self.leaves.bit_length() - 1
        self.nodes = np.zeros(2 * self.leaves, dtype=np.float64)  # node 1 is the root; node 0 is unused

    @property
    def total(self) -> float:
        return float(self.nodes[1])

    def values(self, index) -> np.ndarray:
        return self.nodes[self.leaves + np.asarray(index)]

    def set(self, index, values) -> None:
        """Leaves ``index`` <- ``values`` (a repeated index keeps its last value), then their paths' sums."""
        node = self.leaves + np.asarray(index, dtype=np.int64).reshape(-1)
        self.nodes[node] = np.asarray(values, dtype=np.float64).reshape(-1)
        for _ in range(self.depth):
            node >>= 1  # a parent shared by several leaves is written several times, with the same sum
            self.nodes[node] = self.nodes[2 * node] + self.nodes[2 * node + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """The leaf whose prefix-sum interval [sum_{j<i} v_j, sum_{j<=i} v_j) holds each ``mass`` in [0, total)."""
        mass = np.array(mass, dtype=np.float64).reshape(-1)
        node = np.ones(mass.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = 2 * node
            left_sum = self.nodes[left]
            right = mass >= left_sum
            mass -= np.where(right, left_sum, 0.0)
            node = left + right
        return node - self.leaves


class PrioritizedReplayBuffer(ReplayBuffer):
    """:class:`ReplayBuffer` that samples by priority and returns importance weights and indices with a batch."""

    def __init__(self, capacity: int, obs_dim: int, rng: np.random.Generator, alpha: float = 0.6,
                 eps: float = 1e-3) -> None:
        super().__init__(capacity, obs_dim, rng)
        if not alpha >= 0:
            raise ValueError(f"alpha must be >= 0, got {alpha}")
        if not eps > 0:
            raise ValueError(f"eps must be > 0, got {eps}")
        self.alpha, self.eps = float(alpha), float(eps)
        self.tree = SumTree(self.capacity)
        self.max_priority = 1.0  # p of the next new transition: the largest |delta| + eps seen so far

    def add(self, obs, actions, rewards, next_obs, terminated, n_steps=1) -> None:
        n = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim).shape[0]
        idx = (self.pos + np.arange(n)) % self.capacity
        super().add(obs, actions, rewards, next_obs, terminated, n_steps)
        self.tree.set(idx, np.full(n, self.max_priority ** self.alpha))

    def sample(self, batch_size: int, beta: float = 1.0) -> Batch:
        """``batch_size`` transitions, one from each of ``batch_size`` equal slices of the total priority
        (stratified, as the paper), with weights w_i = (N P(i))^-beta / max w over the batch."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if not 0 <= beta <= 1:
            raise ValueError(f"beta must lie in [0, 1], got {beta}")
        total = self.tree.total
        bounds = np.arange(batch_size + 1) * (total / batch_size)
        mass = self.rng.uniform(bounds[:-1], bounds[1:])
        # Rounding can put a mass at the very top of the total, past the last filled leaf.
        idx = np.minimum(self.tree.find(np.minimum(mass, np.nextafter(total, 0))), self.size - 1)
        probs = self.tree.values(idx) / total
        weights = (self.size * probs) ** (-beta)
        weights /= weights.max()
        return self._batch(idx, weights)

    def update_priorities(self, indices: np.ndarray, td_errors) -> None:
        """p_i <- |delta_i| + eps for the transitions just replayed."""
        priority = np.abs(np.asarray(td_errors, dtype=np.float64).reshape(-1)) + self.eps
        if not np.isfinite(priority).all():
            raise ValueError(f"TD errors must be finite to set priorities, got {priority[~np.isfinite(priority)][:3]}")
        self.max_priority = max(self.max_priority, float(priority.max()))
        self.tree.set(indices, priority ** self.alpha)

    # --- resume ------------------------------------------------------------------------------------

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["priorities"] = torch.from_numpy(self.tree.values(np.arange(self.size)).copy())
        state["max_priority"] = self.max_priority
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        n = self.size
        if "priorities" in state:
            self.tree.set(np.arange(n), state["priorities"].numpy())
            self.max_priority = float(state["max_priority"])
        else:  # a uniform buffer's state: every transition starts equal
            self.tree.set(np.arange(n), np.ones(n))


__all__ = ["PrioritizedReplayBuffer", "SumTree"]
