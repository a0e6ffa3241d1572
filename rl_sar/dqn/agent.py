"""The DQN agent: epsilon-greedy acting, the TD target, one gradient step, the target network (paper 4.1-4.4)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from rl_sar.config import DQNConfig
from rl_sar.dqn.network import NumpyGreedyPolicy, QNetwork
from rl_sar.dqn.checkpoint import check_shapes, rng_state, set_rng_state
from rl_sar.dqn.replay_buffer import Batch


class DQNAgent:
    """Q_theta, its target copy Q_theta^-, and Adam on theta."""

    def __init__(self, obs_dim: int, n_actions: int, config: DQNConfig, rng: np.random.Generator,
                 device: str = "cpu") -> None:
        self.config = config
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        self.rng = rng
        self.device = torch.device(device)
        self.q_net = QNetwork(obs_dim, n_actions, config.hidden_sizes).to(self.device)
        self.target_net = QNetwork(obs_dim, n_actions, config.hidden_sizes).to(self.device)
        self.target_net.requires_grad_(False)
        self.sync_target()
        # fused Adam runs the whole update in one kernel: ~3x cheaper on a CPU than the per-tensor loop
        # (shared/perf-baseline.md section 5). Same algorithm as the paper's Adam step.
        self.optimizer = torch.optim.Adam(self.q_net.parameters(), lr=config.learning_rate, fused=True)
        self._numpy_policy = NumpyGreedyPolicy(self.q_net) if self.device.type == "cpu" else None
        self.gradient_steps = 0

    # --- acting (4.4) ------------------------------------------------------------------------------

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """argmax_a Q_theta(s, a) for a batch of observations."""
        if self._numpy_policy is not None:
            return self._numpy_policy(obs)
        with torch.no_grad():
            q = self.q_net(torch.as_tensor(obs, dtype=torch.float32, device=self.device))
        return q.argmax(dim=-1).cpu().numpy()

    def act(self, obs: np.ndarray, epsilon: float) -> np.ndarray:
        """epsilon-greedy: a random action with probability epsilon, else the greedy one, per row."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        actions = self.greedy(obs)
        explore = self.rng.random(len(actions)) < epsilon
        if explore.any():
            actions[explore] = self.rng.integers(0, self.n_actions, size=int(explore.sum()))
        return actions

    # --- learning (4.2-4.3) --------------------------------------------------------------------------

    def td_target(self, batch: Batch) -> torch.Tensor:
        """y = r + gamma * (1 - terminated) * max_a' Q_theta^-(s', a')  (paper 4.2)."""
        gamma = self.config.gamma
        with torch.no_grad():
            if self.config.double_dqn:
                # Double DQN (an option, not the paper's): theta picks a', theta^- scores it.
                next_a = self.q_net(batch.next_obs).argmax(dim=1, keepdim=True)
                next_q = self.target_net(batch.next_obs).gather(1, next_a).squeeze(1)
            else:
                next_q = self.target_net(batch.next_obs).max(dim=1).values
            return batch.rewards + gamma * (1.0 - batch.terminated) * next_q

    def loss(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """L(theta) = E[(y - Q_theta(s, a))^2] (paper 4.2), or SB3's Huber loss as an option."""
        y = self.td_target(batch)
        q_sa = self.q_net(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
        if self.config.loss == "mse":
            loss = F.mse_loss(q_sa, y)
        else:
            loss = F.smooth_l1_loss(q_sa, y)
        return loss, q_sa

    def update(self, batch: Batch) -> dict[str, float]:
        """One step theta <- theta - alpha * grad L(theta) (paper 4.3, with Adam)."""
        loss, q_sa = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.max_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(self.q_net.parameters(), self.config.max_grad_norm)
        self.optimizer.step()
        self.gradient_steps += 1
        return {"loss": float(loss.detach()), "q_mean": float(q_sa.detach().mean())}

    def sync_target(self) -> None:
        """theta^- <- theta (paper 4.3). In-place copies: ten times cheaper than load_state_dict."""
        with torch.no_grad():
            for t, s in zip(self.target_net.parameters(), self.q_net.parameters()):
                t.copy_(s)

    # --- state for checkpoints (rl_sar/dqn/checkpoint.py writes and reads the files) ---------------

    def state_dict(self) -> dict[str, Any]:
        return {
            "q_net": self.q_net.state_dict(),
            "target_net": self.target_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "gradient_steps": self.gradient_steps,
            "rng": rng_state(self.rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        check_shapes(state["q_net"], self.obs_dim, self.n_actions, source="checkpoint")
        self.q_net.load_state_dict(state["q_net"])
        self.target_net.load_state_dict(state["target_net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.gradient_steps = int(state["gradient_steps"])
        set_rng_state(self.rng, state["rng"])
