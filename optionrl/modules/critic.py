"""Option-value critic Q_Omega(s, .) for all options at once (Bacon et al. 2017)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule

from optionrl import keys
from optionrl.modules.networks import ObservationMLP


class OptionValueCritic(TensorDictModule):
    """Writes ``out_key`` = Q_Omega(s, .), shape [*B, n_options], from an ObservationMLP.

    Q_Omega(s, w) is the option-value function of Bacon et al. 2017 (eq. 1); all K values come
    from one network. ``values(observations)`` is the tensor-level form (:class:`CriticPart`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from optionrl import OptionValueCritic
        >>> from optionrl.modules import ObservationMLP
        >>> critic = OptionValueCritic(ObservationMLP(3, 4, hidden=(8,)), 4)
        >>> td = critic(TensorDict(observation=torch.zeros(5, 3), batch_size=[5]))
        >>> td["option_values"].shape
        torch.Size([5, 4])
        >>> torch.equal(critic.values([torch.zeros(5, 3)]), td["option_values"])
        True
    """

    def __init__(
        self,
        net: ObservationMLP,
        n_options: int,
        *,
        in_keys: Sequence[str] = (keys.OBSERVATION,),
        out_key: str = keys.OPTION_VALUES,
    ):
        super().__init__(net, in_keys=list(in_keys), out_keys=[out_key])
        self.observation_keys = list(in_keys)
        self.n_options = n_options

    def values(self, observations: Sequence[torch.Tensor]) -> torch.Tensor:
        """Q_Omega(s, .) for explicit observation tensors."""
        q = self.module(*observations)
        if q.shape[-1] != self.n_options:
            raise ValueError(
                f"critic network returned {q.shape[-1]} values, expected n_options={self.n_options}"
            )
        return q
