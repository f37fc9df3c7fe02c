"""conf/stage/paper.yaml through the app: option fixed at K_f = 1.0 with beta = 0 in stage 1."""

import pytest

from optionrl.apps.builders import build_schedule
from optionrl.apps.options import OptionTable
from optionrl.apps.train import compose_config, run


def paper_cfg(tmp_path, *overrides):
    return compose_config(
        ["experiment=tiny", "stage=paper", f"run_dir={tmp_path}", "eval.every=0", *overrides]
    )


def test_paper_schedule_resolves_kf_one():
    cfg = paper_cfg("/tmp/unused", "algo.n_options=3", "env.option_features=[0.5,0.75,1.0]")
    schedule = build_schedule(cfg, OptionTable.from_config(cfg))
    first, second = schedule.stages
    assert first.fixed_option == 2 and not first.termination_enabled
    assert set(first.train) == {"intra_option_policy", "critic"}
    assert [p.metric for p in first.plateau] == ["task_level", "episode_return"]
    assert second.is_final and set(second.train) == {
        "intra_option_policy",
        "critic",
        "termination",
        "option_policy",
    }


def test_paper_schedule_without_option_table_is_a_clear_error():
    with pytest.raises(ValueError, match="has no option table"):
        cfg = paper_cfg("/tmp/unused")
        build_schedule(cfg, OptionTable.from_config(cfg))


def test_stage_one_runs_only_the_kf_one_option(tmp_path):
    metrics = run(paper_cfg(tmp_path, "env.option_features=[1.0,0.5]"))
    assert metrics["option_usage/0"] == 1.0
    assert metrics["termination_rate"] == 0.0
    assert metrics["stage"] == 0.0
