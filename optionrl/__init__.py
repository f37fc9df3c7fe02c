"""optionrl: option-critic algorithms (PPOC, option-critic, DAC, interest option-critic,
multi-updates option-critic) for TorchRL.

Never imports ``envs``: environments plug in through TorchRL specs and transforms.

Quick start (one PPOC iteration)::

    env = prepare_env(my_env)    # float64 -> float32, a dict of observations -> one (if needed)
    env = env.append_transform(make_option_transforms(n_options))   # is_init + prev_option
    agent = build_option_agent(env.observation_spec, env.action_spec_unbatched, n_options)
    loss = PPOCLoss(agent, clip_epsilon=0.2, termination_margin=0.01)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)   # not loss constructor args, as in TorchRL
    collector = Collector(env, agent.executor, frames_per_batch=2048, total_frames=...)
    for batch in collector:                      # [*B, T], time last
        loss.value_estimator(batch)              # OptionGAE: advantage, value_target, ...
        for minibatch in batch.reshape(-1).split(256):
            out = loss(minibatch)
            sum(v for k, v in out.items() if k.startswith("loss_")).backward()
            ...

Stage overrides: ``agent.executor.fixed_option = i`` and ``agent.executor.termination_enabled =
False`` change the behaviour, one ``StageBehaviour`` that the executor, the estimators and the
losses all consult; ``agent.set_trainable(part, False)``
freezes ``"intra_option_policy"``, ``"termination"``, ``"option_policy"`` or ``"critic"``.
Custom parts implement the protocols ``IntraOptionPart``, ``TerminationPart``,
``OptionPolicyPart`` and ``CriticPart``. Every public name is listed in ``docs/api.md``.
"""

from optionrl import keys
from optionrl.modules import (
    CriticPart,
    EpsilonGreedyOptionPolicy,
    InterestEpsilonGreedyOptionPolicy,
    InterestFunction,
    InterestPolicyOverOptions,
    IntraOptionPart,
    IntraOptionPolicy,
    OptionAgent,
    OptionExecutor,
    OptionFeature,
    OptionPolicyPart,
    OptionValueCritic,
    PolicyOverOptions,
    StageBehaviour,
    TerminationHead,
    TerminationPart,
    build_option_agent,
    freeze,
    with_interest,
)
from optionrl.objectives import (
    DACGAE,
    DACLoss,
    InterestOptionCriticLoss,
    InterestPPOCLoss,
    MOCEstimator,
    MOCLoss,
    OptionCriticLoss,
    OptionGAE,
    PPOCLoss,
)
from optionrl.train.diagnostics import OptionHealth, option_stats
from optionrl.transforms import make_option_transforms, prepare_env

__all__ = [
    "DACGAE",
    "CriticPart",
    "DACLoss",
    "EpsilonGreedyOptionPolicy",
    "InterestEpsilonGreedyOptionPolicy",
    "InterestFunction",
    "InterestOptionCriticLoss",
    "InterestPPOCLoss",
    "InterestPolicyOverOptions",
    "IntraOptionPart",
    "IntraOptionPolicy",
    "MOCEstimator",
    "MOCLoss",
    "OptionAgent",
    "OptionCriticLoss",
    "OptionExecutor",
    "OptionFeature",
    "OptionGAE",
    "OptionHealth",
    "OptionPolicyPart",
    "OptionValueCritic",
    "PPOCLoss",
    "PolicyOverOptions",
    "StageBehaviour",
    "TerminationHead",
    "TerminationPart",
    "build_option_agent",
    "freeze",
    "keys",
    "make_option_transforms",
    "option_stats",
    "prepare_env",
    "with_interest",
]
