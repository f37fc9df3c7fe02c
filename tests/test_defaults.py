"""One source of defaults: a loss built in Python with only its agent is the loss
``optionrl-train algo=<name>`` builds (issue 35, section 2).

For each option algorithm the CLI path (``compose_config(["algo=<name>"])`` ->
``build_experiment``) and the bare constructor on the same agent must agree on every
hyperparameter attribute of the loss and of its value estimator; no expected number is written
here, so a default changed on one side only fails. The flat ``algo=ppo`` uses TorchRL's
``ClipPPOLoss``, whose own defaults differ from the literature's: the CLI sets the literature's,
and they must be the bare ``PPOCLoss``'s (a PPO-vs-PPOC comparison differs in the options only).
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator

import pytest
import torch
from torch import nn
from torchrl.data import Bounded

from optionrl import (
    DACLoss,
    InterestOptionCriticLoss,
    InterestPPOCLoss,
    MOCLoss,
    OptionCriticLoss,
    PPOCLoss,
    build_option_agent,
)
from optionrl.apps.algorithms import OPTION_ALGORITHMS
from optionrl.apps.experiment import Experiment, build_experiment
from optionrl.apps.options import with_option_count
from optionrl.apps.train import compose_config
from optionrl.modules import ObservationMLP, OptionConditionedMLP
from optionrl.modules.networks import DEFAULT_HIDDEN

#: The loss class each option algorithm's preset builds.
LOSS_OF = {
    "ppoc": PPOCLoss,
    "oc": OptionCriticLoss,
    "dac": DACLoss,
    "moc": MOCLoss,
    "ioc": InterestPPOCLoss,
    "ioc_oc": InterestOptionCriticLoss,
}
#: Constructor arguments that are parts or refused, not hyperparameters.
NOT_HYPERPARAMETERS = {"self", "agent", "policy", "termination", "option_policy", "critic"}
#: TorchRL ``ClipPPOLoss`` attributes that ``PPOCLoss`` has under the same name and meaning.
SHARED_WITH_CLIP_PPO = (
    "clip_epsilon",
    "entropy_coeff",
    "critic_coeff",
    "loss_critic_type",
    "normalize_advantage",
)


def hyperparameters(module: nn.Module) -> dict[str, object]:
    """The public scalar attributes of a loss or value estimator (tensors as Python numbers)."""
    values = {}
    for name, value in vars(module).items():
        if name.startswith("_") or name == "training":
            continue
        if isinstance(value, (bool, int, float, str)):
            values[name] = value
    for name, buffer in module.named_buffers(recurse=False):
        if buffer.dim() == 0 and not name.startswith("_"):
            values[name] = buffer.item()
    return values


def constructor_defaults(cls: type) -> set[str]:
    """Names of the keyword arguments with a default, over ``cls``'s constructors (a subclass
    passing ``**kwargs`` on inherits its parent's)."""
    names = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass) or klass is nn.Module:
            continue
        for name, param in inspect.signature(klass.__init__).parameters.items():
            if param.default is not inspect.Parameter.empty and param.default is not None:
                names.add(name)
    return names - NOT_HYPERPARAMETERS


def cli_experiment(algo: str) -> Iterator[Experiment]:
    cfg = with_option_count(compose_config([f"algo={algo}", "eval.every=0"]))
    torch.manual_seed(0)
    experiment = build_experiment(cfg, with_eval_env=False)
    try:
        yield experiment
    finally:
        experiment.close()


@pytest.fixture(scope="module", params=OPTION_ALGORITHMS)
def option_experiment(request: pytest.FixtureRequest) -> Iterator[Experiment]:
    yield from cli_experiment(request.param)


@pytest.fixture(scope="module")
def ppo_experiment() -> Iterator[Experiment]:
    yield from cli_experiment("ppo")


def test_every_option_algorithm_has_its_loss_here():
    assert set(LOSS_OF) == set(OPTION_ALGORITHMS)


def test_bare_loss_has_the_cli_hyperparameters(option_experiment):
    cli = option_experiment.algorithm.loss
    loss_class = LOSS_OF[option_experiment.algorithm.name]
    assert type(cli) is loss_class
    bare = loss_class(option_experiment.algorithm.agent)
    assert constructor_defaults(loss_class) <= set(hyperparameters(bare)), (
        "a constructor default is not stored under its own name: compare it here"
    )
    assert hyperparameters(bare) == hyperparameters(cli)


def test_bare_value_estimator_has_the_cli_hyperparameters(option_experiment):
    cli = option_experiment.algorithm.loss
    bare = type(cli)(option_experiment.algorithm.agent).make_value_estimator()
    assert type(bare.value_estimator) is type(cli.value_estimator)
    assert hyperparameters(bare.value_estimator) == hyperparameters(cli.value_estimator)


def test_flat_ppo_cli_has_the_bare_ppoc_ppo_settings(ppo_experiment):
    ppo = ppo_experiment.algorithm.loss
    agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
    ppoc = PPOCLoss(agent).make_value_estimator()
    ours, theirs = hyperparameters(ppoc), hyperparameters(ppo)
    assert {k: ours[k] for k in SHARED_WITH_CLIP_PPO} == {
        k: pytest.approx(theirs[k]) for k in SHARED_WITH_CLIP_PPO
    }
    ours, theirs = hyperparameters(ppoc.value_estimator), hyperparameters(ppo.value_estimator)
    assert {k: ours[k] for k in ("gamma", "lmbda")} == {
        k: pytest.approx(theirs[k]) for k in ("gamma", "lmbda")
    }


#: The presets on ``_ppo_base.yaml`` (option-critic's, ``oc`` and ``ioc_oc``, narrow the width).
PPO_STYLE = ("ppo", "ppoc", "dac", "moc", "ioc")


@pytest.mark.parametrize("algo", PPO_STYLE)
def test_hidden_is_defaulted_once(algo):
    """``algo.hidden`` of the PPO-style presets and the networks' Python default are one value,
    ``DEFAULT_HIDDEN`` (issue 34: it was written in 8 places): a width changed there changes
    the CLI and the Python path together."""
    assert list(compose_config([f"algo={algo}"]).algo.hidden) == list(DEFAULT_HIDDEN)
    for function in (build_option_agent, OptionConditionedMLP, ObservationMLP):
        assert inspect.signature(function).parameters["hidden"].default is DEFAULT_HIDDEN


def test_a_saved_config_without_the_keys_added_since_builds_with_the_schemas_defaults():
    """A run saved before ``algo.epsilon``, ``interest``, ``deliberation_cost``,
    ``termination_lr`` and ``diversity_bonus`` existed is read as their schema
    default (``schema.with_algo_defaults``, the one place): the same networks, optimiser groups
    and value estimator as a config composed today."""
    from omegaconf import OmegaConf, open_dict

    overrides = ["algo=ppoc", "env=gym", "env.factory.env_name=Pendulum-v1", "algo.n_options=2"]
    today = with_option_count(compose_config(overrides))
    saved = OmegaConf.create(OmegaConf.to_container(today, resolve=True))
    added = ("epsilon", "interest", "deliberation_cost", "termination_lr", "diversity_bonus")
    with open_dict(saved):
        for key in added:
            del saved.algo[key]
    built = [build_experiment(cfg, with_eval_env=False) for cfg in (today, saved)]
    try:
        new, old = (b.algorithm for b in built)
        assert [g["lr"] for g in old.param_groups] == [g["lr"] for g in new.param_groups]
        assert old.loss.value_estimator.deliberation_cost == 0.0
        assert old.loss.value_estimator.diversity_bonus == 0.0
        shapes = {k: v.shape for k, v in old.model.state_dict().items()}
        assert shapes == {k: v.shape for k, v in new.model.state_dict().items()}
    finally:
        for b in built:
            b.close()
