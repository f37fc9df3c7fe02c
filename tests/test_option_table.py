"""The option table is one object: n_options follows from env.option_features when there are
features, must agree when both are given, and defaults otherwise."""

import pytest

from optionrl.apps.options import DEFAULT_N_OPTIONS, OptionTable, with_option_count
from optionrl.apps.schema import ConfigError
from optionrl.apps.train import compose_config


def test_snake_env_with_the_default_algo_takes_one_option_per_feature():
    cfg = compose_config(["env=snake_goal"])  # algo=ppoc with n_options: null
    table = OptionTable.from_config(cfg)
    assert table.n_options == len(cfg.env.option_features) == 3
    assert table.features == (0.5, 0.75, 1.0) and table.feature_key == "kf"
    assert with_option_count(cfg).algo.n_options == 3  # recorded in the saved config


def test_paper_preset_gets_six_options_from_its_kf_table():
    cfg = compose_config(["experiment=snake_ppoc"])
    assert OptionTable.from_config(cfg).n_options == 6


def test_disagreeing_n_options_names_both_keys():
    cfg = compose_config(["env=snake_goal", "algo.n_options=4"])
    with pytest.raises(ConfigError, match=r"algo\.n_options=4 but env\.option_features has 3"):
        OptionTable.from_config(cfg)


def test_without_features_n_options_is_given_or_defaults():
    assert OptionTable.from_config(compose_config(["algo.n_options=3"])).n_options == 3
    assert OptionTable.from_config(compose_config([])).n_options == DEFAULT_N_OPTIONS
    assert OptionTable.from_config(compose_config(["algo=ppo"])) is None


@pytest.mark.parametrize(
    ("distribution", "name"), [("tanh_normal", "TanhNormal"), ("normal", "IndependentNormal")]
)
def test_flat_ppo_honours_algo_distribution(distribution, name):
    from optionrl.apps.experiment import build_experiment

    cfg = compose_config(["algo=ppo", f"algo.distribution={distribution}", "env.num_envs=1"])
    experiment = build_experiment(cfg, with_eval_env=False)
    td = experiment.env.reset()
    assert type(experiment.algorithm.policy.get_dist(td)).__name__ == name
    experiment.close()


def test_flat_ppo_refuses_an_unknown_distribution():
    from optionrl.apps.experiment import build_experiment

    with pytest.raises(ValueError, match=r"algo\.distribution must be 'tanh_normal' or 'normal'"):
        build_experiment(compose_config(["algo=ppo", "algo.distribution=beta"]))
