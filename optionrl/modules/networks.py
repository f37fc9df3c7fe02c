"""Plain ``nn.Module`` networks conditioned on an option index.

Two parameterisations (docs/design.md §4, paper Sec. IV-C):

* ``"shared"`` — one MLP takes ``[s, e(w)]`` where ``e(w)`` is a one-hot code of the option or a
  row of an option feature table (the paper feeds the frequency ratio K_f of the option):
  ``f(s, w) = MLP([s, e(w)])``.
* ``"per_option_heads"`` — a shared trunk and one linear head per option:
  ``f(s, w) = W_w h(s) + b_w`` with ``h = MLP_trunk(s)``; with ``hidden=()`` there is no trunk
  (``h(s) = s``), which for a one-hot state is the tabular option-critic of Bacon et al. 2017.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import nn
from torchrl.modules import MLP

Parameterisation = Literal["shared", "per_option_heads"]
PARAMETERISATIONS: tuple[str, ...] = ("shared", "per_option_heads")
#: Hidden layer widths of every MLP unless told otherwise (paper Sec. VI: two tanh layers of 128);
#: the one place this default is written (the networks, the agent factory, ``algo.hidden``).
DEFAULT_HIDDEN: tuple[int, ...] = (128, 128)


def check_option_index(option: torch.Tensor, n_options: int) -> None:
    """Raise ``ValueError`` if ``option`` is not an integer tensor with values in [0, n_options)."""
    if option.dtype.is_floating_point or option.dtype == torch.bool:
        raise ValueError(
            f"option indices must be an integer tensor, got dtype {option.dtype}; "
            "store options as int64 indices"
        )
    if not option.numel() or torch.compiler.is_compiling():
        return  # (a compiled graph cannot read the bounds without breaking in two)
    low, high = (int(v) for v in torch.aminmax(option))  # one reduction on the acting path
    if low < 0 or high >= n_options:
        raise ValueError(
            f"unknown option index: values must lie in [0, {n_options - 1}], got "
            f"min={low}, max={high}"
        )


def concat_observations(observations: Sequence[torch.Tensor], obs_dim: int) -> torch.Tensor:
    """Concatenate observation tensors along the last dim and check the total width."""
    obs = observations[0] if len(observations) == 1 else torch.cat(list(observations), -1)
    if obs.shape[-1] != obs_dim:
        shapes = [tuple(o.shape) for o in observations]
        raise ValueError(
            f"observation shape mismatch: the network expects {obs_dim} features in the last "
            f"dimension, got input shapes {shapes}; check obs_dim / the in_keys of the module"
        )
    return obs


def make_mlp(in_dim: int, out_dim: int, hidden: Sequence[int], activation: type[nn.Module]) -> MLP:
    """TorchRL MLP ``in_dim -> hidden... -> out_dim`` (the paper's: :data:`DEFAULT_HIDDEN`)."""
    return MLP(
        in_features=in_dim,
        out_features=out_dim,
        num_cells=list(hidden),
        activation_class=activation,
    )


class OptionEncoding(nn.Module):
    """e(w): one-hot code of the option (``table=None``) or a row of a feature table.

    With ``table`` of shape [K] (e.g. the K_f value of each option, paper Sec. IV-C) or [K, d],
    ``e(w) = table[w]`` as a float vector of width 1 or d.
    """

    def __init__(self, n_options: int, table: Sequence[float] | torch.Tensor | None = None):
        super().__init__()
        if n_options < 1:
            raise ValueError(f"n_options must be >= 1, got {n_options}")
        self.n_options = n_options
        if table is None:
            self.register_buffer("table", torch.eye(n_options))
        else:
            table = torch.as_tensor(table, dtype=torch.get_default_dtype())
            if table.ndim == 1:
                table = table.unsqueeze(-1)
            if table.ndim != 2 or table.shape[0] != n_options:
                raise ValueError(
                    f"option feature table must have shape [n_options] or [n_options, d] with "
                    f"n_options={n_options}, got shape {tuple(table.shape)}"
                )
            self.register_buffer("table", table.clone())

    @property
    def dim(self) -> int:
        return self.table.shape[-1]

    def forward(self, option: torch.Tensor) -> torch.Tensor:
        check_option_index(option, self.n_options)
        # = self.table[option], without reading a 0-d index into Python (a compiled graph's break)
        return nn.functional.embedding(option, self.table)


class OptionConditionedMLP(nn.Module):
    """f(s, w) with output width ``out_dim``; see the module docstring for the two forms.

    ``forward(*observations, option)`` concatenates the observation tensors (last dim must total
    ``obs_dim``) and takes the option index tensor (int64, shape = batch shape) last.
    """

    def __init__(
        self,
        obs_dim: int,
        n_options: int,
        out_dim: int,
        *,
        hidden: Sequence[int] = DEFAULT_HIDDEN,
        parameterisation: Parameterisation = "shared",
        option_features: Sequence[float] | torch.Tensor | None = None,
        activation: type[nn.Module] = nn.Tanh,
    ):
        super().__init__()
        if parameterisation not in PARAMETERISATIONS:
            raise ValueError(
                f"parameterisation must be one of {PARAMETERISATIONS}, got {parameterisation!r}"
            )
        if parameterisation == "per_option_heads" and option_features is not None:
            raise ValueError(
                "option_features are only used by parameterisation='shared'; "
                "per_option_heads has one head per option and needs no option input"
            )
        self.obs_dim = obs_dim
        self.n_options = n_options
        self.out_dim = out_dim
        self.parameterisation = parameterisation
        if parameterisation == "shared":
            self.encoding = OptionEncoding(n_options, option_features)
            self.body = make_mlp(obs_dim + self.encoding.dim, out_dim, hidden, activation)
        elif hidden:
            self.body = nn.Sequential(
                make_mlp(obs_dim, hidden[-1], hidden[:-1], activation), activation()
            )
            self.heads = nn.Linear(hidden[-1], out_dim * n_options)
        else:
            self.body = nn.Identity()
            self.heads = nn.Linear(obs_dim, out_dim * n_options)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        *observations, option = inputs
        obs = concat_observations(observations, self.obs_dim)
        if self.parameterisation == "shared":
            code = self.encoding(option).to(obs.dtype)
            code = code.expand(*obs.shape[:-1], code.shape[-1])
            return self.body(torch.cat([obs, code], -1))
        check_option_index(option, self.n_options)
        out = self.heads(self.body(obs))
        out = out.unflatten(-1, (self.n_options, self.out_dim))
        index = option.reshape(*option.shape, 1, 1).expand(*out.shape[:-2], 1, self.out_dim)
        return out.gather(-2, index).squeeze(-2)


class ObservationMLP(nn.Module):
    """g(s): an MLP over the concatenated observations (no option input)."""

    def __init__(
        self,
        obs_dim: int,
        out_dim: int,
        *,
        hidden: Sequence[int] = DEFAULT_HIDDEN,
        activation: type[nn.Module] = nn.Tanh,
    ):
        super().__init__()
        self.obs_dim = obs_dim
        self.body = make_mlp(obs_dim, out_dim, hidden, activation)

    def forward(self, *observations: torch.Tensor) -> torch.Tensor:
        return self.body(concat_observations(observations, self.obs_dim))
