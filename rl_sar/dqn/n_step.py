"""n-step returns: turn each env's stream of one-step transitions into n-step ones (Sutton and Barto 7.1).

The n-step TD target bootstraps n steps later:

    y_t = r_t + gamma r_{t+1} + ... + gamma^{n-1} r_{t+n-1} + gamma^n (1 - terminated) max_a' Q^-(s_{t+n}, a')

so a reward reaches the value of the state n steps before it in one update
instead of n. The collector keeps, per env, the last n - 1 steps not yet
stored; each new step completes the oldest one. When an episode ends, every
pending step is stored with the rest of the episode's rewards and the
episode's last state: a terminal end stops the bootstrap, a time limit
(truncation) does not (the buffer's contract: only ``terminated`` is terminal).
With n = 1 it passes transitions through unchanged. A resumed run restarts its
episodes, so the steps pending at a checkpoint are not saved.
"""

from __future__ import annotations

import collections

import numpy as np


class NStepCollector:
    """Per-env queues of pending steps for ``n_envs`` envs."""

    def __init__(self, n: int, gamma: float, n_envs: int) -> None:
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.n, self.gamma = int(n), float(gamma)
        self.pending: list[collections.deque] = [collections.deque() for _ in range(n_envs)]

    def push(self, obs, actions, rewards, next_obs, terminated, done) -> list[tuple]:
        """One vector step in; the transitions it completes out, as (obs, action, R, s', terminated, k).

        ``next_obs`` is each env's real next state (its final observation where
        the episode ended), ``done`` = terminated or truncated.
        """
        if self.n == 1:
            return [(obs, actions, rewards, next_obs, terminated, 1)]
        out = []
        for i, queue in enumerate(self.pending):
            queue.append((obs[i], actions[i], float(rewards[i])))
            if done[i]:
                while queue:  # the episode is over: every pending step ends at its last state
                    out.append(self._emit(queue, next_obs[i], bool(terminated[i])))
                    queue.popleft()
            elif len(queue) == self.n:
                out.append(self._emit(queue, next_obs[i], False))
                queue.popleft()
        if not out:
            return []
        cols = list(zip(*out))
        return [(np.stack(cols[0]), np.asarray(cols[1]), np.asarray(cols[2]), np.stack(cols[3]),
                 np.asarray(cols[4]), np.asarray(cols[5]))]

    def _emit(self, queue, next_obs, terminated: bool) -> tuple:
        """The transition of the oldest pending step: R = sum_k gamma^k r_{t+k} over the queue."""
        ret = 0.0
        for k, (_, _, r) in enumerate(queue):
            ret += self.gamma ** k * r
        first_obs, first_action, _ = queue[0]
        return first_obs, first_action, ret, next_obs, terminated, len(queue)
