"""The DQN agent: epsilon-greedy acting, the TD target, one gradient step, the target network (paper 4.1-4.4)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from rl_sar.config import DQNConfig
from rl_sar.dqn.network import NumpyGreedyPolicy, QNetwork
from rl_sar.dqn import explicit_grad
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
        self._params = list(self.q_net.parameters())
        if config.update == "explicit":
            # The hand-written step (explicit_grad.py) keeps theta, theta^- and the gradient as flat vectors
            # whose slices are the layers' weights: clip, Adam and the target copy are then one array each.
            # It computes in numpy, on views of the same memory as the torch parameters.
            self._flat = explicit_grad.flatten_parameters(self.q_net)
            self._flat_target = explicit_grad.flatten_parameters(self.target_net)
            theta, theta_target = self._flat.numpy(), self._flat_target.numpy()
            self._flat_grad = np.zeros_like(theta)
            self._grad_views = explicit_grad.layer_views(self.q_net, self._flat_grad)
            self._layers = explicit_grad.layer_views(self.q_net, theta)
            self._target_layers = explicit_grad.layer_views(self.target_net, theta_target)
            self.optimizer = explicit_grad.FlatAdam(theta, lr=config.learning_rate)
        else:
            # fused Adam runs the whole update in one kernel: measured about 3x cheaper on a CPU than the
            # per-tensor loop (182 us against 556 us a step for this network). Same algorithm.
            self.optimizer = torch.optim.Adam(self._params, lr=config.learning_rate, fused=True)
        self.sync_target()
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
        """y = r + gamma^n * (1 - terminated) * max_a' Q_theta^-(s', a')  (paper 4.2; n = 1 unless n-step),
        minus the advantage-learning term when that option is on (:meth:`action_gap_term`)."""
        discount = self.discount(batch)
        with torch.no_grad():
            if self.config.double_dqn:
                # Double DQN (an option, not the paper's): theta picks a', theta^- scores it.
                next_a = self.q_net(batch.next_obs).argmax(dim=1, keepdim=True)
                next_q = self.target_net(batch.next_obs).gather(1, next_a).squeeze(1)
            else:
                next_q = self.target_net(batch.next_obs).max(dim=1).values
            y = batch.rewards + discount * (1.0 - batch.terminated) * next_q
            if self.config.advantage_learning > 0:
                y = y - self.action_gap_term(self.target_net(batch.obs), batch.actions)
            return y

    def action_gap_term(self, target_q_s: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """alpha * (max_b Q_theta^-(s, b) - Q_theta^-(s, a)): advantage learning (Bellemare et al. 2016).

        Subtracted from the target, it pushes every action that is not the best one further below it,
        by alpha times its gap: the fixed point keeps the best action's value and widens the action gap,
        so small errors in Q flip the greedy choice less often (a policy that dithers between two
        nearly equal actions flies back and forth). alpha = 0 is plain Q-learning.
        """
        q_sa = target_q_s.gather(1, actions.unsqueeze(1)).squeeze(1)
        return self.config.advantage_learning * (target_q_s.amax(dim=1) - q_sa)

    def discount(self, batch: Batch):
        """gamma ** n for each transition of n env steps (Sutton and Barto 7.1); gamma when all are one step."""
        if batch.n_steps is None:
            return self.config.gamma
        return torch.pow(self.config.gamma, batch.n_steps)

    def loss(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(L, Q_theta(s, a), y): L(theta) = E[huber(y - Q_theta(s, a))] (SB3's loss, the default), or
        E[(y - Q_theta(s, a))^2] (paper 4.2); each term times its importance weight under prioritized replay.

        The one departure from the paper's squared error: with it the greedy policy was measured to
        learn worse here (README, "Choices"); ``loss="mse"`` restores it.
        """
        y = self.td_target(batch)
        q_sa = self.q_net(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
        if self.config.loss == "mse":
            per_transition = F.mse_loss(q_sa, y, reduction="none")
        else:
            per_transition = F.smooth_l1_loss(q_sa, y, reduction="none")
        if batch.weights is not None:  # prioritized replay's importance weights
            per_transition = batch.weights * per_transition
        return per_transition.mean(), q_sa, y

    def update(self, batch: Batch) -> dict[str, Any]:
        """One step theta <- theta - alpha * grad L(theta) (paper 4.3, with Adam).

        Returns the loss and mean Q (floats, for the logs) and ``td_errors``, y - Q_theta(s, a) before
        the step (numpy, for prioritized replay's priorities).
        """
        if self.config.update == "explicit":
            loss, q_sa, y = self._explicit_gradients(batch)
            self.optimizer.step(self._flat_grad)
        else:
            loss_t, q_t, y_t = self.loss(batch)
            self.optimizer.zero_grad(set_to_none=True)
            loss_t.backward()
            if self.config.max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(self._params, self.config.max_grad_norm)
            self.optimizer.step()
            loss, q_sa, y = float(loss_t.detach()), q_t.detach().cpu().numpy(), y_t.cpu().numpy()
        self.gradient_steps += 1
        return {"loss": loss, "q_mean": float(q_sa.mean()), "td_errors": y - q_sa}

    def _explicit_gradients(self, batch: Batch) -> tuple[float, np.ndarray, np.ndarray]:
        """The same gradient as :meth:`loss` + ``backward()`` + clipping, by hand (explicit_grad.py), into
        ``self._flat_grad``; returns (L, Q_theta(s, a), y) as a float and numpy arrays."""
        cfg = self.config
        y = self._explicit_td_target(batch)
        obs, actions, rows = batch.obs.numpy(), batch.actions.numpy(), np.arange(len(batch.actions))
        acts = explicit_grad.forward(self._layers, obs)
        q_sa = acts[-1][rows, actions]
        weights = None if batch.weights is None else batch.weights.numpy()
        loss, grad_q_sa = explicit_grad.td_loss_grad(q_sa, y, cfg.loss, weights)
        grad_q = np.zeros_like(acts[-1])
        grad_q[rows, actions] = grad_q_sa
        explicit_grad.backward(self._layers, acts, grad_q, out=self._grad_views)
        if cfg.max_grad_norm > 0:
            explicit_grad.clip_grad_norm(self._flat_grad, cfg.max_grad_norm)
        return loss, q_sa, y

    def _explicit_td_target(self, batch: Batch) -> np.ndarray:
        """:meth:`td_target` in numpy, on the explicit update's layer views (the same y to float32 precision)."""
        cfg = self.config
        next_obs, actions, rows = batch.next_obs.numpy(), batch.actions.numpy(), np.arange(len(batch.actions))
        next_q = explicit_grad.q_values(self._target_layers, next_obs)
        if cfg.double_dqn:
            next_best = next_q[rows, explicit_grad.q_values(self._layers, next_obs).argmax(axis=1)]
        else:
            next_best = next_q.max(axis=1)
        discount = self.discount(batch)
        if isinstance(discount, torch.Tensor):
            discount = discount.numpy()
        y = batch.rewards.numpy() + discount * (1.0 - batch.terminated.numpy()) * next_best
        if cfg.advantage_learning > 0:
            q_s = explicit_grad.q_values(self._target_layers, batch.obs.numpy())
            y -= cfg.advantage_learning * (q_s.max(axis=1) - q_s[rows, actions])
        return y

    @property
    def learning_rate(self) -> float:
        """The Adam step size the next update uses."""
        if self.config.update == "explicit":
            return self.optimizer.lr
        return self.optimizer.param_groups[0]["lr"]

    def set_learning_rate(self, lr: float) -> None:
        """The Adam step size of the next updates (a learning-rate schedule calls this)."""
        if self.config.update == "explicit":
            self.optimizer.lr = float(lr)
        else:
            for group in self.optimizer.param_groups:
                group["lr"] = float(lr)

    def sync_target(self) -> None:
        """theta^- <- theta (paper 4.3). In-place copies: ten times cheaper than load_state_dict."""
        with torch.no_grad():
            if self.config.update == "explicit":
                self._flat_target.copy_(self._flat)
                return
            for t, s in zip(self.target_net.parameters(), self.q_net.parameters()):
                t.copy_(s)

    # --- state for checkpoints (rl_sar/dqn/checkpoint.py writes and reads the files) ---------------

    def state_dict(self) -> dict[str, Any]:
        return {
            # clones: the explicit update's parameters are views of one flat tensor, which torch.save
            # would otherwise write whole under every name
            "q_net": {k: v.clone() for k, v in self.q_net.state_dict().items()},
            "target_net": {k: v.clone() for k, v in self.target_net.state_dict().items()},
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
