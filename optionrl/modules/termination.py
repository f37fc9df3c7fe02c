"""Termination function beta(s, w) in [0, 1] (Bacon et al. 2017; paper Sec. IV-C).

beta(s, w) = sigmoid(f(s, w)) with f an :class:`OptionConditionedMLP` of output width 1 (shared
network with the option as input — the paper's choice — or per-option heads).
The acting module reads w_{t-1} (``"prev_option"``): the executor evaluates beta(s_t, w_{t-1}).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from optionrl import keys
from optionrl.modules.networks import OptionConditionedMLP


class _SigmoidScalar(nn.Module):
    """beta = sigmoid(f(s, w)) with the trailing width-1 dim removed."""

    def __init__(self, net: OptionConditionedMLP):
        super().__init__()
        if net.out_dim != 1:
            raise ValueError(f"a termination network needs out_dim=1, got {net.out_dim}")
        self.net = net

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(*inputs)).squeeze(-1)


class TerminationHead(TensorDictModule):
    """Writes ``out_key`` = beta(s, w) with w read from ``option_key`` (default w_{t-1}).

    ``prob(observations, option)`` is the tensor-level form (:class:`TerminationPart`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from optionrl import TerminationHead
        >>> from optionrl.modules import OptionConditionedMLP
        >>> head = TerminationHead(OptionConditionedMLP(3, 2, 1, hidden=(8,)))
        >>> td = TensorDict(observation=torch.zeros(4, 3), prev_option=torch.tensor([0, 1, 0, 1]),
        ...                 batch_size=[4])
        >>> beta = head(td)["termination_prob"]
        >>> beta.shape, bool(((beta > 0) & (beta < 1)).all())
        (torch.Size([4]), True)
        >>> torch.equal(head.prob([td["observation"]], td["prev_option"]), beta)
        True
    """

    def __init__(
        self,
        net: OptionConditionedMLP,
        *,
        in_keys: Sequence[str] = (keys.OBSERVATION,),
        option_key: str = keys.PREV_OPTION,
        out_key: str = keys.TERMINATION_PROB,
    ):
        super().__init__(_SigmoidScalar(net), in_keys=[*in_keys, option_key], out_keys=[out_key])
        self.observation_keys = list(in_keys)
        self.n_options = net.n_options

    def prob(self, observations: Sequence[torch.Tensor], option: torch.Tensor) -> torch.Tensor:
        """beta(s, w) for explicit tensors (used by the value estimator and the losses)."""
        return self.module(*observations, option)
