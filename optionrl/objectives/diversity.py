"""How differently the options act at a state: the diversity of Kamat & Precup's
diversity-enriched option-critic (DEOC, and its termination objective, TDEOC; "Diversity-Enriched
Option-Critic", 2020; public code: anandkamat05/TDEOC, PPOC-based).

    D(s) = 2 / (K (K - 1)) sum_{i < j} (KL(pi_i || pi_j) + KL(pi_j || pi_i)) / 2,
    pi_w = pi(. | s, w),

the mean symmetric KL divergence between the intra-option policies over the pairs of options:
0 where every option acts alike, large where they differ. DEOC's code measures the options'
disagreement with the cross-entropy -sum pi_i log pi_j = H(pi_i) + KL(pi_i || pi_j); this keeps
its divergence part only, so that the measure does not reward an option for acting at random,
and it is exact and analytic for the tanh-normal, normal and categorical policies of optionrl
(the tanh is a bijection, under which KL is invariant).

TDEOC's termination objective (``termination_objective="diversity"`` of PPOC and option-critic)
replaces the advantage in the termination gradient with the standardised diversity at s_t,

    L_beta = -c_beta mean_{t: not is_init} beta(s_t, w_{t-1}) D_hat(s_t),
    D_hat = (D - mean D) / std D over those steps,

so options learn to end where the options differ most (where choosing matters) and to run on
where they act alike.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from optionrl.modules.protocols import IntraOptionPart


def policy_observation_keys(policy: IntraOptionPart) -> list[NestedKey]:
    """The entries pi(. | s, w) reads besides the option: its ``in_keys`` but ``option_key``
    (what a caller that sets the option itself, for every option, must provide)."""
    return [key for key in policy.in_keys if key != policy.option_key]


@torch.no_grad()
def option_diversity(policy: IntraOptionPart, tensordict: TensorDictBase) -> torch.Tensor:
    """D(s) at the states of ``tensordict`` (batch [*B]) -> [*B], without gradient (the
    objectives hold it constant); zeros for one option. The policy is evaluated twice on
    [*B, K (K - 1) / 2], one option of each pair at a time.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> from optionrl import build_option_agent
        >>> agent = build_option_agent(3, Categorical(4), 2, hidden=(8,))
        >>> td = TensorDict(observation=torch.randn(5, 3), batch_size=[5])
        >>> diversity = option_diversity(agent.policy, td)
        >>> diversity.shape, bool((diversity >= 0).all())
        (torch.Size([5]), True)
    """
    n_options = policy.n_options
    batch = tensordict.batch_size
    if n_options < 2:
        return torch.zeros(batch)
    first, second = torch.triu_indices(n_options, n_options, offset=1)
    observation_keys = policy_observation_keys(policy)

    def pair_dist(options: torch.Tensor) -> torch.distributions.Distribution:
        pairs = options.numel()
        expanded = tensordict.select(*observation_keys).unsqueeze(-1).expand(*batch, pairs)
        expanded.set(policy.option_key, options.expand(*batch, pairs))
        return policy.get_dist(expanded)

    p, q = pair_dist(first), pair_dist(second)
    kl = torch.distributions.kl_divergence
    return (0.5 * (kl(p, q) + kl(q, p))).mean(-1)
