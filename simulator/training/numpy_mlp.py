"""The DQN's Q-network, forward, backward and Adam, in float32 numpy.

Why: with a 64×64 MLP and batches of 32, a torch gradient step is almost all per-operation
overhead (~0.5 ms, ten times the arithmetic). Here the parameters live in one flat float32
vector, so Adam and the gradient-norm clip are a handful of vector operations, and a step
costs ~0.1 ms. The arithmetic is torch's: `Linear` (y = x Wᵀ + b), ReLU, the optional
plan-hint skip connection (`controller/model/plan_hint.py`), Huber loss
(`smooth_l1_loss`, beta 1, mean), `clip_grad_norm_` and `Adam` (betas 0.9/0.999, eps 1e-8,
bias-corrected). A test checks gradients and updates against torch. Weights are read from and
written back to the SB3 network, so the saved model is an ordinary SB3 policy.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Adam", "NumpyMlp", "clip_grad_norm"]

F32 = np.float32
HINT_SIZE = 3


class NumpyMlp:
    """MLP with ReLU hidden layers; with `hint`, the dueling plan-hint head of PlanHintQNetwork."""

    def __init__(self, shapes: list[tuple[int, int]], hint: bool) -> None:
        self.shapes = shapes  # (out, in) per Linear layer
        self.hint = hint
        sizes = [o * i + o for o, i in shapes] + ([1] if hint else [])
        self.flat = np.zeros(sum(sizes), dtype=F32)
        self.views: list[tuple[NDArray[np.float32], NDArray[np.float32]]] = []
        offset = 0
        for out, inp in shapes:
            weight = self.flat[offset : offset + out * inp].reshape(out, inp)
            offset += out * inp
            bias = self.flat[offset : offset + out]
            offset += out
            self.views.append((weight, bias))
        self.hint_slice = slice(offset, offset + 1) if hint else None

    @classmethod
    def from_torch(cls, q_net: Any) -> NumpyMlp:
        """Copy an SB3 QNetwork (or PlanHintQNetwork) into a new flat-vector MLP."""
        import torch

        linears = [m for m in q_net.q_net if isinstance(m, torch.nn.Linear)]
        hint = hasattr(q_net, "hint_weight")
        mlp = cls([(int(m.weight.shape[0]), int(m.weight.shape[1])) for m in linears], hint)
        mlp.load_torch(q_net)
        return mlp

    def load_torch(self, q_net: Any) -> None:
        """Read the weights of a torch network with the same layout."""
        import torch

        linears = [m for m in q_net.q_net if isinstance(m, torch.nn.Linear)]
        for (weight, bias), module in zip(self.views, linears, strict=True):
            weight[...] = module.weight.detach().numpy()
            bias[...] = module.bias.detach().numpy()
        if self.hint_slice is not None:
            self.flat[self.hint_slice] = float(q_net.hint_weight.detach())

    def store_torch(self, q_net: Any, flat: NDArray[np.float32] | None = None) -> None:
        """Write weights (these, or a saved flat vector) into a torch network."""
        import torch

        source = NumpyMlp(self.shapes, self.hint)
        source.flat[...] = self.flat if flat is None else flat
        linears = [m for m in q_net.q_net if isinstance(m, torch.nn.Linear)]
        with torch.no_grad():
            for (weight, bias), module in zip(source.views, linears, strict=True):
                module.weight.copy_(torch.from_numpy(weight.copy()))
                module.bias.copy_(torch.from_numpy(bias.copy()))
            if source.hint_slice is not None:
                q_net.hint_weight.fill_(float(source.flat[source.hint_slice][0]))

    def forward(
        self, x: NDArray[np.float32], flat: NDArray[np.float32] | None = None
    ) -> NDArray[np.float32]:
        """Q-values of a batch (with another parameter vector, e.g. the target's, if given)."""
        return self._forward(x, flat)[0]

    def _forward(
        self, x: NDArray[np.float32], flat: NDArray[np.float32] | None = None
    ) -> tuple[NDArray[np.float32], list[NDArray[np.float32]]]:
        views = self.views if flat is None else self._views_of(flat)
        activations = [x]
        out = x
        for i, (weight, bias) in enumerate(views):
            out = out @ weight.T + bias
            if i < len(views) - 1:
                out = np.maximum(out, F32(0))
                activations.append(out)
        if self.hint:
            hint_weight = (self.flat if flat is None else flat)[self.hint_slice][0]
            advantage = out[:, 1:]
            centred = advantage - advantage.mean(axis=1, keepdims=True)
            out = out[:, :1] + centred + hint_weight * x[:, -HINT_SIZE:]
        return out, activations

    def _views_of(self, flat: NDArray[np.float32]) -> list[tuple[Any, Any]]:
        views, offset = [], 0
        for out, inp in self.shapes:
            views.append(
                (
                    flat[offset : offset + out * inp].reshape(out, inp),
                    flat[offset + out * inp : offset + out * inp + out],
                )
            )
            offset += out * inp + out
        return views

    def loss_gradient(
        self, x: NDArray[np.float32], actions: NDArray[np.int64], target: NDArray[np.float32]
    ) -> tuple[float, NDArray[np.float32]]:
        """Huber loss of Q(x, a) against `target` (mean over the batch) and its gradient."""
        q, activations = self._forward(x)
        rows = np.arange(len(actions))
        diff = q[rows, actions] - target
        absolute = np.abs(diff)
        loss = float(np.mean(np.where(absolute < 1, 0.5 * diff * diff, absolute - 0.5)))
        grad_q = np.zeros_like(q)
        grad_q[rows, actions] = np.clip(diff, -1, 1) / F32(len(actions))
        return loss, self.backward(x, activations, grad_q)

    def backward(
        self,
        x: NDArray[np.float32],
        activations: list[NDArray[np.float32]],
        grad_q: NDArray[np.float32],
    ) -> NDArray[np.float32]:
        """Gradient of the parameters given dLoss/dQ for a batch (activations from _forward)."""
        grad = np.zeros_like(self.flat)
        grad_views = self._views_of(grad)
        upstream = grad_q
        if self.hint:
            grad[self.hint_slice] = np.sum(grad_q * x[:, -HINT_SIZE:])
            total = grad_q.sum(axis=1, keepdims=True)
            upstream = np.concatenate([total, grad_q - total / F32(grad_q.shape[1])], axis=1)
        for i in range(len(self.views) - 1, -1, -1):
            weight, _ = self.views[i]
            grad_weight, grad_bias = grad_views[i]
            grad_weight[...] = upstream.T @ activations[i]
            grad_bias[...] = upstream.sum(axis=0)
            if i:
                upstream = (upstream @ weight) * (activations[i] > 0)
        return grad


class Adam:
    """torch.optim.Adam (no weight decay, no amsgrad) over one flat parameter vector."""

    def __init__(self, params: NDArray[np.float32], learning_rate: float) -> None:
        self.params = params
        self.learning_rate = learning_rate
        self.beta1, self.beta2, self.eps = 0.9, 0.999, 1e-8
        self.m = np.zeros_like(params)
        self.v = np.zeros_like(params)
        self.t = 0

    def step(self, grad: NDArray[np.float32]) -> None:
        """One update, in place."""
        self.t += 1
        self.m += (1 - self.beta1) * (grad - self.m)
        self.v *= self.beta2
        self.v += (1 - self.beta2) * grad * grad
        correction1 = 1 - self.beta1**self.t
        correction2 = 1 - self.beta2**self.t
        denominator = np.sqrt(self.v) / np.sqrt(correction2) + self.eps
        self.params -= F32(self.learning_rate / correction1) * self.m / denominator


def clip_grad_norm(grad: NDArray[np.float32], max_norm: float) -> None:
    """torch.nn.utils.clip_grad_norm_ over the whole vector, in place."""
    norm = float(np.sqrt(np.dot(grad, grad)))
    coefficient = max_norm / (norm + 1e-6)
    if coefficient < 1:
        grad *= F32(coefficient)
