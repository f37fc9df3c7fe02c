"""StageBehaviour: what a training stage changes in the acting policy, and every rule that follows.

A stage (:mod:`optionrl.stages`) may force one option w* and may switch termination off. The
acting :class:`~optionrl.modules.OptionExecutor` holds the current :class:`StageBehaviour`
(``executor.stage_behaviour``), and everything that must evaluate the policy that actually acted
(the value estimators, DAC's and MOC's master policy and posteriors) asks it, so that each rule
is written here once:

    beta^b(s, w)       = 0                       if termination is disabled
                       = 1                       if w* is forced and w != w* (a forced switch)
                       = beta(s, w)              otherwise             (:meth:`termination_prob`)
    pi_Omega^b(. | s)  = 1[. = w*]               if w* is forced (a point mass)
                       = pi_Omega(. | s)         otherwise             (:meth:`option_probs`)
    (w_t, log pi_Omega^b(w_t | s_t)) = (w*, 0)   if w* is forced       (:meth:`choose_option`)
    V^b(s)             = Q(s, w*)                if w* is forced, else V(s)   (:meth:`state_value`)

At an episode start nothing is overridden (there is no option in force), so the executor keeps
beta(s_0, .) there (``episode_start``). Which parts *learn* in a stage is the stage's own
business (:attr:`optionrl.stages.Stage.train`, applied with ``requires_grad``); the acting
policy does not depend on it.

The object is a frozen dataclass of plain data: :meth:`to_dict` / :meth:`from_dict` carry it to
collector worker processes (:mod:`optionrl.train.collectors`) and back.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from numbers import Integral
from typing import Any

import torch
from torch.nn.functional import one_hot


@dataclass(frozen=True)
class StageBehaviour:
    """The acting policy's stage overrides: a forced option and whether termination is on.

    Args:
        fixed_option: ``None`` (pi_Omega chooses) or the index w* of the option every step uses.
        termination_enabled: ``False`` treats beta as 0: an option runs until the episode ends.

    Each rule of the module docstring is one method; the callables passed to them compute the
    learned quantity and are only called when the behaviour needs it (no network pass for a
    quantity the stage overrides).

    Examples:
        >>> import torch
        >>> stage = StageBehaviour(fixed_option=1, termination_enabled=False)
        >>> option = torch.tensor([1, 0, 1])
        >>> stage.termination_prob(option, lambda: torch.full((3,), 0.5)).tolist()
        [0.0, 1.0, 0.0]
        >>> stage.option_probs(lambda: None, (2,), n_options=3).tolist()
        [[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]
        >>> q = torch.tensor([[1.0, 2.0, 3.0]])
        >>> stage.state_value(q, lambda: q.max(-1).values).tolist()
        [2.0]
        >>> StageBehaviour().termination_prob(option, lambda: torch.full((3,), 0.5)).tolist()
        [0.5, 0.5, 0.5]
        >>> StageBehaviour.from_dict(stage.to_dict()) == stage, stage.to_dict()
        (True, {'fixed_option': 1, 'termination_enabled': False})
        >>> stage.checked(n_options=1)
        Traceback (most recent call last):
        ...
        ValueError: fixed_option must be None or an int in [0, 0], got 1
    """

    fixed_option: int | None = None
    termination_enabled: bool = True

    def __post_init__(self) -> None:
        value = self.fixed_option
        if value is not None:
            if not isinstance(value, Integral) or isinstance(value, bool) or value < 0:
                raise ValueError(f"fixed_option must be None or an int >= 0, got {value!r}")
            object.__setattr__(self, "fixed_option", int(value))
        if not isinstance(self.termination_enabled, bool):
            raise ValueError(
                f"termination_enabled must be a bool, got {self.termination_enabled!r}"
            )

    @property
    def forced(self) -> bool:
        """Whether an option is forced (pi_Omega is not consulted)."""
        return self.fixed_option is not None

    def checked(self, n_options: int) -> StageBehaviour:
        """``self``, or ``ValueError`` if the fixed option is not an index of ``n_options``."""
        if self.fixed_option is not None and self.fixed_option >= n_options:
            raise ValueError(
                f"fixed_option must be None or an int in [0, {n_options - 1}], "
                f"got {self.fixed_option!r}"
            )
        return self

    # -- the rules ---------------------------------------------------------------------------
    def termination_prob(
        self,
        option: torch.Tensor,
        beta: Callable[[], torch.Tensor],
        episode_start: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """beta^b(s, w) [*B] of the option in force ``option`` [*B]: ``beta()`` (the termination
        head's beta(s, option), not called when termination is disabled), 0 where termination
        is disabled, 1 where the forced option overrides ``option`` != w* (except where
        ``episode_start``, as no option is in force there)."""
        if self.termination_enabled:
            prob = beta()
        else:
            prob = torch.zeros(option.shape, dtype=torch.get_default_dtype(), device=option.device)
        if self.fixed_option is None:
            return prob
        overridden = option != self.fixed_option
        if episode_start is not None:
            overridden = overridden & ~episode_start
        return torch.where(overridden, torch.ones_like(prob), prob)

    def option_probs(
        self,
        probs: Callable[[], torch.Tensor],
        batch_shape: torch.Size | tuple[int, ...],
        n_options: int,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> torch.Tensor:
        """pi_Omega^b(. | s) [*batch_shape, n_options]: the point mass 1[. = w*] (in ``dtype``,
        default torch's default dtype) when an option is forced, else ``probs()`` =
        pi_Omega(. | s)."""
        if self.fixed_option is None:
            return probs()
        fixed = torch.full(tuple(batch_shape), self.fixed_option, device=device)
        return one_hot(fixed, n_options).to(dtype or torch.get_default_dtype())

    def choose_option(
        self,
        previous: torch.Tensor,
        draw: Callable[[], tuple[torch.Tensor, torch.Tensor]],
        log_prob_dtype: torch.dtype | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(w_t, log pi_Omega^b(w_t | s_t)), both shaped like ``previous`` = w_{t-1}: (w*, 0) when
        an option is forced (the choice is deterministic), else ``draw()``."""
        if self.fixed_option is None:
            return draw()
        option = torch.full_like(previous, self.fixed_option)
        dtype = log_prob_dtype or torch.get_default_dtype()
        return option, torch.zeros(previous.shape, dtype=dtype, device=previous.device)

    def state_value(self, q: torch.Tensor, value: Callable[[], torch.Tensor]) -> torch.Tensor:
        """V^b(s) [*B] from ``q`` = Q(s, .) [*B, K]: Q(s, w*) when an option is forced (the
        expectation of Q under the point mass), else ``value()`` (the estimator's V(s) rule)."""
        if self.fixed_option is None:
            return value()
        return q[..., self.fixed_option]

    # -- plain data --------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """``{"fixed_option": int | None, "termination_enabled": bool}``: plain data for worker
        processes and checkpoints."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StageBehaviour:
        """The behaviour :meth:`to_dict` wrote (unknown keys are an error)."""
        unknown = set(data) - {"fixed_option", "termination_enabled"}
        if unknown:
            raise ValueError(f"unknown StageBehaviour fields {sorted(unknown)}")
        return cls(**data)


#: No stage overrides: pi_Omega chooses, the termination head terminates.
FREE = StageBehaviour()


def stage_behaviour_of(source: Any) -> StageBehaviour:
    """The :class:`StageBehaviour` of ``source``: ``None`` (no behaviour given: :data:`FREE`),
    a ``StageBehaviour`` itself, or an object holding one as ``stage_behaviour`` (the acting
    :class:`~optionrl.modules.OptionExecutor`, read at each call so that a stage change is seen).

    Examples:
        >>> stage_behaviour_of(None) == FREE, stage_behaviour_of(StageBehaviour(2)).fixed_option
        (True, 2)
    """
    if source is None:
        return FREE
    if isinstance(source, StageBehaviour):
        return source
    behaviour = getattr(source, "stage_behaviour", None)
    if not isinstance(behaviour, StageBehaviour):
        raise TypeError(
            f"behaviour must be None, a StageBehaviour or hold one as .stage_behaviour "
            f"(an OptionExecutor); got {type(source).__name__}"
        )
    return behaviour
