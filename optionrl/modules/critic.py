"""Option-value critic Q_Omega(s, .) for all options at once (Bacon et al. 2017)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule

from optionrl import keys
from optionrl.modules.networks import ObservationMLP


class OptionValueCritic(TensorDictModule):
    """Writes ``out_key`` = Q_Omega(s, .), shape [*B, n_options], from an ObservationMLP."""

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
