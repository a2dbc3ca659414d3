"""SB3 DQN policy whose Q-network is the plan hint plus a learned correction.

`Q(s, a) = V(s) + w · hint_a(s) + A(s, a) - mean_a' A(s, a')` — a dueling head on an MLP plus a
skip connection from the observation's plan-hint features (the exact DP's value of action a on
the forecast, relative to the best action; see `controller/core/observation.py`). `w` is a
learned scalar (initial value `HINT_WEIGHT`) and the MLP's output layer starts at zero, so the
untrained agent acts exactly like the planner (ties go to idle, as in the DP). The state value
V(s) is shared by the actions, so learning it does not disturb their order; only the advantage
correction A can overrule the planner, which it learns where that pays on the training data.
It is an ordinary SB3 `DQN` policy class: bundles save and load with `DQN.save`/`DQN.load`
(SB3 stores the class by reference, so the daemon imports it from here).
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

__all__ = ["PlanHintDQNPolicy", "PlanHintQNetwork"]

HINT_SIZE = 3
"""The last three observation values are the hint, in action order (idle, charge, discharge)."""
HINT_WEIGHT = 10.0
"""Initial skip weight: hint gaps of a tenth of a unit already outweigh a unit of correction."""


class PlanHintQNetwork(QNetwork):
    """QNetwork with a skip connection from the plan-hint features to the Q-values."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        layers = create_mlp(
            self.features_dim, int(self.action_space.n) + 1, self.net_arch, self.activation_fn
        )
        self.q_net = nn.Sequential(*layers)  # outputs: V, then A per action
        self.hint_weight = nn.Parameter(torch.tensor(HINT_WEIGHT))
        output = self.q_net[-1]
        assert isinstance(output, nn.Linear)
        nn.init.zeros_(output.weight)
        nn.init.zeros_(output.bias)

    def forward(self, obs: torch.Tensor | dict[str, torch.Tensor]) -> torch.Tensor:
        """Hint-weighted planner values plus the MLP's correction."""
        assert isinstance(obs, torch.Tensor)  # a Box observation, never a Dict
        out: torch.Tensor = self.q_net(self.extract_features(obs, self.features_extractor))
        value, advantage = out[:, :1], out[:, 1:]
        centred = advantage - advantage.mean(dim=1, keepdim=True)
        return value + centred + self.hint_weight * obs[:, -HINT_SIZE:]


class PlanHintDQNPolicy(DQNPolicy):
    """DQNPolicy building `PlanHintQNetwork`s (online and target)."""

    def make_q_net(self) -> PlanHintQNetwork:
        """Same arguments as SB3's QNetwork."""
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return PlanHintQNetwork(**net_args).to(self.device)
