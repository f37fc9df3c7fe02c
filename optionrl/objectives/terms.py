"""Per-sample loss terms as pure tensor functions (each returns a tensor of the batch shape).

* clipped surrogate (PPO, Schulman et al. 2017; PPOC, Klissarov et al. 2017):
  L = -min(rho A, clip(rho, 1 - eps, 1 + eps) A), rho = exp(log pi - log pi_old);
* policy gradient (option-critic, Bacon et al. 2017, intra-option policy gradient theorem):
  L = -log pi * A;
* termination (Bacon et al. 2017 termination gradient theorem, with margin xi as the
  deliberation cost of Harb et al. 2018): L = beta(s_t, w_{t-1}) (Q(s_t, w_{t-1}) - V(s_t) + xi),
  the bracket held constant;
* masked mean: sum(x m) / max(sum(m), 1) (:func:`masked_means` shares m's count over terms);
* usage balance (optionrl's own regulariser against collapse): KL(u_bar || uniform) =
  sum_k u_bar_k log(K u_bar_k), u_bar = mean_t pi_Omega(. | s_t), the marginal option usage
  the policy over options implies over the batch's states.
"""

from __future__ import annotations

import math

import torch


def clipped_surrogate(
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantage: torch.Tensor,
    clip_epsilon: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(-min(rho A, clip(rho) A), clipped indicator); the clip acts on log rho as in TorchRL."""
    log_weight = log_prob - old_log_prob
    clipped = log_weight.clamp(math.log1p(-clip_epsilon), math.log1p(clip_epsilon))
    gain = torch.minimum(log_weight.exp() * advantage, clipped.exp() * advantage)
    return -gain, (clipped != log_weight)


def policy_gradient(log_prob: torch.Tensor, advantage: torch.Tensor) -> torch.Tensor:
    """-log pi * A with A held constant."""
    return -log_prob * advantage.detach()


def termination_objective(
    beta: torch.Tensor, option_advantage: torch.Tensor, margin: float
) -> torch.Tensor:
    """beta (A_Omega + xi) with A_Omega = Q(s, w_prev) - V(s) held constant."""
    return beta * (option_advantage.detach() + margin)


def masked_mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``values`` over the entries where ``mask`` is True (0 if none)."""
    return masked_means(mask, values)[0]


def masked_means(mask: torch.Tensor | None, *values: torch.Tensor) -> list[torch.Tensor]:
    """``[masked_mean(x, mask) for x in values]``, forming m and sum(m) once for all of them."""
    if mask is None:
        return [x.mean() for x in values]
    mask = mask.to(values[0].dtype)
    count = mask.sum().clamp_min(1.0)
    return [(x * mask).sum() / count for x in values]


def standardize(advantage: torch.Tensor) -> torch.Tensor:
    """(A - mean(A)) / max(std(A), eps), the same rule as TorchRL's PPO ``normalize_advantage``."""
    eps = torch.finfo(torch.float).resolution
    return (advantage - advantage.mean()) / advantage.std().clamp_min(eps)


def entropy(dist: torch.distributions.Distribution) -> torch.Tensor:
    """Analytic entropy if the distribution has one, else the 1-sample estimate -log p(x~p)."""
    try:
        return dist.entropy()
    except NotImplementedError:
        sample = dist.rsample() if dist.has_rsample else dist.sample()
        return -dist.log_prob(sample)


def termination_rate_penalty(mean_beta: torch.Tensor, target_duration: float) -> torch.Tensor:
    """(beta_bar - 1/D)^2 of the batch's mean termination probability beta_bar against the rate
    1/D of executions lasting D steps on average (a geometric duration of mean D); 0 exactly at
    that rate, differentiable in ``mean_beta``. It asks for *how often* options end, not where:
    the termination objective still decides which states end them.

    Examples:
        >>> termination_rate_penalty(torch.tensor(0.1), 10.0)
        tensor(0.)
        >>> round(termination_rate_penalty(torch.tensor(0.6), 10.0).item(), 4)  # (0.6 - 0.1)^2
        0.25
    """
    return (mean_beta - 1.0 / target_duration) ** 2


def usage_balance(probs: torch.Tensor) -> torch.Tensor:
    """KL(u_bar || uniform) = sum_k u_bar_k log(K u_bar_k) >= 0 of the marginal usage
    u_bar = mean over every batch dim of ``probs`` [*B, K] (0 log 0 = 0); 0 exactly when the
    options are used evenly, log K when one takes every state. A scalar, differentiable in
    ``probs``.

    Examples:
        >>> usage_balance(torch.tensor([[0.5, 0.5], [0.5, 0.5]]))
        tensor(0.)
        >>> round(usage_balance(torch.tensor([[1.0, 0.0], [1.0, 0.0]])).item(), 4)  # log 2
        0.6931
    """
    marginal = probs.reshape(-1, probs.shape[-1]).mean(0)
    n_options = probs.shape[-1]
    return torch.xlogy(marginal, marginal * n_options).sum()
