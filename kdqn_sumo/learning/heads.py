"""The dueling head of the DQN family (Wang et al. 2016, "Dueling Network Architectures for Deep
Reinforcement Learning", eq. 9), an option of the learner (``LearnerConfig.dueling``).

The Q-network's body (the MLP or the KAN) emits ``n_actions + 1`` outputs instead of
``n_actions``: output 0 is the state value V(s), outputs 1.. the advantages A(s, a), and

    Q(s, a) = V(s) + A(s, a) - mean_a' A(s, a').

For the MLP that is the paper's two streams on a shared trunk, each stream one linear layer
(the last linear layer with one more output is exactly a value and an advantage layer side by
side). For the KAN it is the last KAN layer with one more output neuron: V is a KAN output like
the advantages, with its own edge functions from every hidden neuron, and the KAN's
regularizer (eq. 8) and sharing (eq. 9) apply to the body as without the head (the output layer
is never shared). Subtracting the mean advantage makes V and A identifiable (Wang et al. Sec.
3): the advantages of a state average to 0, V(s) is the mean of Q(s, .).
"""

from __future__ import annotations

from torch import Tensor, nn


class DuelingHead(nn.Module):
    """Q = V + A - mean(A) on top of ``body``, a network with ``n_actions + 1`` outputs."""

    def __init__(self, body: nn.Module, n_actions: int) -> None:
        super().__init__()
        self.body = body
        self.n_actions = int(n_actions)
        # the KAN's eq. 8 regularizer, reached through the head (the learner asks the Q-network)
        self.has_regularization = bool(getattr(body, "has_regularization", False))

    def value_and_advantages(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """V(s) as (B, 1) and A(s, .) as (B, n_actions), as the body emits them."""
        out = self.body(x)
        return out[:, :1], out[:, 1:]

    def forward(self, x: Tensor) -> Tensor:
        value, adv = self.value_and_advantages(x)
        return value + adv - adv.mean(dim=1, keepdim=True)

    def regularization(self) -> Tensor:
        return self.body.regularization()

    def add_regularization_grad_(self) -> Tensor:
        return self.body.add_regularization_grad_()
