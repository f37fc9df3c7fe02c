"""Policies over options pi_Omega(w | s).

* :class:`PolicyOverOptions`: pi_Omega(w | s) = softmax(g(s))_w (PPOC, Klissarov et al. 2017).
* :class:`EpsilonGreedyOptionPolicy`: pi_Omega(w | s) = eps / K + (1 - eps) [w = argmax_w' Q(s, w')]
  (classic option-critic, Bacon et al. 2017).

Both expose ``dist(observations, option_values) -> torch.distributions.Categorical`` so the
executor, the value estimator (V(s) = sum_w pi_Omega(w|s) Q(s, w)) and the losses treat them alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch.distributions import Categorical

from optionrl import keys
from optionrl.modules.networks import ObservationMLP


class PolicyOverOptions(TensorDictModule):
    """Writes ``out_key`` = logits of pi_Omega(. | s) from an :class:`ObservationMLP`.

    pi_Omega(w | s) = softmax(g(s))_w, the policy over options PPOC trains (Klissarov et al.
    2017). ``dist(observations)`` is the tensor-level form (:class:`OptionPolicyPart`).

    Examples:
        >>> import torch
        >>> from optionrl import PolicyOverOptions
        >>> from optionrl.modules import ObservationMLP
        >>> policy = PolicyOverOptions(ObservationMLP(3, 4, hidden=(8,)), 4)
        >>> dist = policy.dist([torch.zeros(5, 3)])
        >>> dist.probs.shape, torch.allclose(dist.probs.sum(-1), torch.ones(5))
        (torch.Size([5, 4]), True)
    """

    def __init__(
        self,
        net: ObservationMLP,
        n_options: int,
        *,
        in_keys: Sequence[str] = (keys.OBSERVATION,),
        out_key: str = keys.OPTION_LOGITS,
    ):
        super().__init__(net, in_keys=list(in_keys), out_keys=[out_key])
        self.observation_keys = list(in_keys)
        self.n_options = n_options

    def dist(
        self, observations: Sequence[torch.Tensor], option_values: torch.Tensor | None = None
    ) -> Categorical:
        """pi_Omega(. | s) = softmax(g(s)); ``option_values`` is unused."""
        logits = self.module(*observations)
        if logits.shape[-1] != self.n_options:
            raise ValueError(
                f"option-policy network returned {logits.shape[-1]} logits, "
                f"expected n_options={self.n_options}"
            )
        return Categorical(logits=logits, validate_args=False)

    def get_dist(self, tensordict: TensorDictBase) -> Categorical:
        return self.dist([tensordict.get(k) for k in self.observation_keys])


class EpsilonGreedyOptionPolicy(TensorDictModuleBase):
    """pi_Omega(w | s) = eps / K + (1 - eps) 1[w = argmax Q(s, .)] (no parameters of its own).

    As a TensorDict module it reads ``option_values`` (Q_Omega(s, .), written by the critic) and
    writes their greedy-mixture probabilities to ``out_key``. This is the policy over options of
    the classic option-critic (Bacon et al. 2017), trained by :class:`OptionCriticLoss` through Q.

    Examples:
        >>> import torch
        >>> from optionrl import EpsilonGreedyOptionPolicy
        >>> policy = EpsilonGreedyOptionPolicy(4, epsilon=0.2)
        >>> q = torch.tensor([[0.0, 3.0, 1.0, -1.0]])
        >>> policy.probs(q)
        tensor([[0.0500, 0.8500, 0.0500, 0.0500]])
        >>> policy.dist([], q).mode.tolist()
        [1]
    """

    def __init__(
        self,
        n_options: int,
        epsilon: float = 0.05,
        *,
        option_values_key: str = keys.OPTION_VALUES,
        out_key: str = "option_probs",
    ):
        super().__init__()
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.n_options = n_options
        self.epsilon = epsilon
        #: pi_Omega reads no observation: only Q_Omega(s, .), passed to ``dist``.
        self.observation_keys: list[str] = []
        self.in_keys = [option_values_key]
        self.out_keys = [out_key]

    def probs(self, option_values: torch.Tensor) -> torch.Tensor:
        greedy = torch.nn.functional.one_hot(option_values.argmax(-1), self.n_options)
        return self.epsilon / self.n_options + (1.0 - self.epsilon) * greedy.to(option_values)

    def dist(
        self, observations: Sequence[torch.Tensor], option_values: torch.Tensor | None = None
    ) -> Categorical:
        if option_values is None:
            raise ValueError(
                "EpsilonGreedyOptionPolicy needs Q_Omega(s, .): pass option_values "
                "(give the executor / estimator a critic)"
            )
        return Categorical(probs=self.probs(option_values.detach()), validate_args=False)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], self.probs(tensordict.get(self.in_keys[0])))
        return tensordict
