"""OptionFeature: write table[w] for the option w in force (e.g. the snake's K_f per option)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from optionrl import keys
from optionrl.modules.networks import check_option_index


class OptionFeature(TensorDictModuleBase):
    """out = table[w]; a [K] table gives shape [*B], a [K, d] table gives [*B, d].

    Append it to the executor (``TensorDictSequential(executor, OptionFeature(kf_values,
    out_key="kf"))``) so the environment receives the option's physical parameter.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from optionrl import OptionFeature
        >>> feature = OptionFeature([0.5, 1.0, 2.0], out_key="kf")
        >>> td = TensorDict(option=torch.tensor([2, 0, 1]), batch_size=[3])
        >>> feature(td)["kf"].tolist()
        [2.0, 0.5, 1.0]
    """

    def __init__(
        self,
        table: Sequence[float] | Sequence[Sequence[float]] | torch.Tensor,
        in_key: str = keys.OPTION,
        out_key: str = "option_feature",
    ):
        super().__init__()
        table = torch.as_tensor(table, dtype=torch.get_default_dtype())
        if table.ndim not in (1, 2) or table.shape[0] == 0:
            raise ValueError(
                f"OptionFeature table must have shape [K] or [K, d] with K >= 1, "
                f"got {tuple(table.shape)}"
            )
        self.register_buffer("table", table.clone())
        self.in_keys = [in_key]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        option = tensordict.get(self.in_keys[0])
        check_option_index(option, self.table.shape[0])
        tensordict.set(self.out_keys[0], self.table[option])
        return tensordict
