"""The DQN gradient step written out by hand: the MLP's forward and backward pass as matrix products.

Why this exists: the Q-network is tiny (38-64-64-7 by default), so one
autograd step spends almost all its time in PyTorch's per-operation
bookkeeping (graph building, hooks, ``zero_grad``, the clip's per-tensor
norms), not in arithmetic: about 1.3 ms per step at batch 128 on our 2-core
CPU, against about 0.3 ms here (``bench/gradient_step.py`` prints both).
The maths is the same as :meth:`DQNAgent.loss` + ``backward()``, and the tests
check the gradients against autograd's on random batches to float32
precision. The autograd version in ``agent.py`` stays the reference, and
``DQNConfig.update="autograd"`` selects it.

Notation, for layer l with weights W_l (out x in) and bias b_l:
    z_l = h_{l-1} W_l^T + b_l,   h_l = relu(z_l)   (no relu on the last layer: q = z_L)
and backward, with g_L = dL/dq:
    dW_l = g_l^T h_{l-1},   db_l = sum_rows g_l,   g_{l-1} = (g_l W_l) * [z_{l-1} > 0]
"""

from __future__ import annotations

from typing import Sequence

import torch


def linear_layers(network: torch.nn.Module) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(W, b) of each ``nn.Linear`` of a QNetwork, as plain tensors sharing the parameters' storage."""
    return [(m.weight.detach(), m.bias.detach()) for m in network.modules() if isinstance(m, torch.nn.Linear)]


def forward(layers: Sequence[tuple[torch.Tensor, torch.Tensor]], x: torch.Tensor) -> list[torch.Tensor]:
    """Activations [x, h_1, ..., h_{L-1}, q] of the MLP (no autograd graph)."""
    acts = [x]
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        z = torch.addmm(b, acts[-1], w.t())
        acts.append(z.clamp_(min=0.0) if i < last else z)
    return acts


def q_values(layers: Sequence[tuple[torch.Tensor, torch.Tensor]], x: torch.Tensor) -> torch.Tensor:
    h = x
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = torch.addmm(b, h, w.t())
        if i < last:
            h.clamp_(min=0.0)
    return h


def backward(layers: Sequence[tuple[torch.Tensor, torch.Tensor]], acts: Sequence[torch.Tensor],
             grad_q: torch.Tensor, out: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> None:
    """Write (dL/dW, dL/db) of every layer into ``out``, given dL/dq and the activations of :func:`forward`."""
    g = grad_q
    for i in range(len(layers) - 1, -1, -1):
        w, _ = layers[i]
        h_in = acts[i]
        torch.mm(g.t(), h_in, out=out[i][0])
        torch.sum(g, dim=0, out=out[i][1])
        if i > 0:
            # relu'(z) = [z > 0] = [h > 0], since h = relu(z)
            g = g.mm(w).mul_(h_in > 0)


def flatten_parameters(network: torch.nn.Module) -> torch.Tensor:
    """Move a network's parameters into one flat tensor and make each parameter a view of it.

    One tensor instead of six lets the clip and Adam run as a few operations
    on one vector instead of a loop over tensors (PyTorch's cost on a CPU is
    per operation, not per number, at this size).
    """
    params = list(network.parameters())
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    offset = 0
    for p in params:
        n = p.numel()
        p.data = flat[offset:offset + n].view_as(p)
        offset += n
    return flat


def views_like(network: torch.nn.Module, flat: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(W, b) views of ``flat`` laid out as :func:`flatten_parameters` laid out the network's parameters."""
    views, offset = [], 0
    for m in network.modules():
        if isinstance(m, torch.nn.Linear):
            pair = []
            for p in (m.weight, m.bias):
                pair.append(flat[offset:offset + p.numel()].view_as(p))
                offset += p.numel()
            views.append(tuple(pair))
    return views


def td_loss_grad(q_sa: torch.Tensor, y: torch.Tensor, loss: str,
                 weights: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(L, dL/dq_sa) of the mean TD loss over the batch, L = mean_i w_i l(q_i - y_i) with l Huber (delta 1)
    or squared error, and w_i = 1 unless importance weights are given."""
    d = q_sa - y
    n = d.numel()
    if loss == "mse":
        per, grad = d.square(), d.mul(2.0 / n)
    else:
        a = d.abs()
        per, grad = torch.where(a < 1.0, 0.5 * d.square(), a - 0.5), d.clamp(-1.0, 1.0).div_(n)
    if weights is None:
        return per.mean(), grad
    return (weights * per).mean(), grad.mul_(weights)


def clip_grad_norm(flat_grad: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scale the gradient in place so that its L2 norm is at most ``max_norm`` (as
    ``torch.nn.utils.clip_grad_norm_``: factor min(1, max_norm / (norm + 1e-6))); returns the norm."""
    norm = flat_grad.norm()
    flat_grad.mul_((max_norm / (norm + 1e-6)).clamp_(max=1.0))
    return norm


class FlatAdam:
    """Adam (Kingma and Ba, 2015) on one flat parameter vector, as ``torch.optim.Adam`` computes it:

        m_t = beta1 m_{t-1} + (1 - beta1) g_t,      v_t = beta2 v_{t-1} + (1 - beta2) g_t^2
        theta_t = theta_{t-1} - lr / (1 - beta1^t) * m_t / (sqrt(v_t / (1 - beta2^t)) + eps)

    Six tensor operations a step, where ``torch.optim.Adam`` spends most of
    its ~150 us in Python bookkeeping around its (fused) kernel.
    """

    def __init__(self, param: torch.Tensor, lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.param, self.lr, self.betas, self.eps = param, float(lr), betas, float(eps)
        self.exp_avg = torch.zeros_like(param)
        self.exp_avg_sq = torch.zeros_like(param)
        self._denom = torch.empty_like(param)
        self.t = 0

    @torch.no_grad()
    def step(self, grad: torch.Tensor) -> None:
        beta1, beta2 = self.betas
        self.t += 1
        self.exp_avg.lerp_(grad, 1.0 - beta1)                          # m_t
        self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)  # v_t
        bias1, bias2 = 1.0 - beta1 ** self.t, 1.0 - beta2 ** self.t
        torch.sqrt(self.exp_avg_sq, out=self._denom).div_(bias2 ** 0.5).add_(self.eps)
        self.param.addcdiv_(self.exp_avg, self._denom, value=-self.lr / bias1)

    def state_dict(self) -> dict:
        return {"kind": "flat_adam", "t": self.t, "exp_avg": self.exp_avg.clone(),
                "exp_avg_sq": self.exp_avg_sq.clone(), "lr": self.lr, "betas": list(self.betas), "eps": self.eps}

    def load_state_dict(self, state: dict) -> None:
        if state.get("kind") != "flat_adam":
            raise ValueError("this optimizer state was written by the autograd update (torch.optim.Adam); "
                             "resume it with --update autograd")
        if state["exp_avg"].shape != self.exp_avg.shape:
            raise ValueError(f"optimizer state for {state['exp_avg'].numel()} parameters cannot be loaded "
                             f"into a network of {self.exp_avg.numel()}")
        self.t = int(state["t"])
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
