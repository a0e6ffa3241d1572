"""The DQN agent: epsilon-greedy acting, the TD target, one gradient step, the target network (paper 4.1-4.4)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from rl_sar.config import DQNConfig
from rl_sar.dqn.network import NumpyGreedyPolicy, QNetwork
from rl_sar.dqn.replay_buffer import Batch

CHECKPOINT_FORMAT = "rl_sar.dqn/1"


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

    # --- checkpoints ------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        return {
            "q_net": self.q_net.state_dict(),
            "target_net": self.target_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "gradient_steps": self.gradient_steps,
            "rng": _rng_state(self.rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        check_shapes(state["q_net"], self.obs_dim, self.n_actions, source="checkpoint")
        self.q_net.load_state_dict(state["q_net"])
        self.target_net.load_state_dict(state["target_net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.gradient_steps = int(state["gradient_steps"])
        _set_rng_state(self.rng, state["rng"])


def network_shapes(q_state: dict[str, torch.Tensor]) -> tuple[int, int, tuple[int, ...]]:
    """(obs_dim, n_actions, hidden_sizes) of a QNetwork state dict."""
    weights = [v for k, v in q_state.items() if k.endswith("weight")]
    if not weights:
        raise ValueError("not a Q-network state dict: it holds no weight tensors")
    return int(weights[0].shape[1]), int(weights[-1].shape[0]), tuple(int(w.shape[0]) for w in weights[:-1])


def check_shapes(q_state: dict, obs_dim: int, n_actions: int, source: str = "checkpoint") -> None:
    """Raise if a network was trained for another observation size or action count."""
    ck_obs, ck_act, _ = network_shapes(q_state)
    if (ck_obs, ck_act) != (obs_dim, n_actions):
        raise ValueError(f"{source} was trained for observation size {ck_obs} and {ck_act} actions, "
                         f"but the env has observation size {obs_dim} and {n_actions} actions")


def save_atomic(obj: Any, path: str | os.PathLike) -> None:
    """torch.save to a temp file in the same directory, then rename: a kill never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(obj, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True`` (no arbitrary code from the file)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a corrupt or foreign file
        raise ValueError(f"cannot read checkpoint {path}: {exc}") from exc
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not an rl_sar DQN checkpoint (format {CHECKPOINT_FORMAT!r})")
    return ck


def load_policy(path: str | os.PathLike, obs_dim: int | None = None, n_actions: int | None = None) -> QNetwork:
    """The frozen Q-network of a checkpoint, checked against the env's shapes when given."""
    ck = load_checkpoint(path)
    q_state = ck["q_net"]
    ck_obs, ck_act, hidden = network_shapes(q_state)
    if obs_dim is not None and n_actions is not None:
        check_shapes(q_state, obs_dim, n_actions, source=f"checkpoint {path}")
    net = QNetwork(ck_obs, ck_act, hidden)
    net.load_state_dict(q_state)
    net.eval()
    net.requires_grad_(False)
    return net


def _rng_state(rng: np.random.Generator) -> dict:
    return _to_plain(rng.bit_generator.state)


def _set_rng_state(rng: np.random.Generator, state: dict) -> None:
    rng.bit_generator.state = state


def _to_plain(value):
    """Nested dict of ints/strs (numpy's bit generator state) for weights_only loading."""
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    if isinstance(value, (np.integer,)):
        return int(value)
    return value
