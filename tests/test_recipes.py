"""examples/recipes/: each recipe runs on its quick budget and does what docs/recipes.md says:
the runs train, the custom networks learn, both paths switch the regularisers on alike, and
the option-health numbers lie in their ranges."""

from __future__ import annotations

import importlib
import math
import re
import subprocess
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "examples" / "recipes"


@pytest.fixture(scope="module")
def recipe() -> Iterator[Callable[[str], ModuleType]]:
    """``recipe(name)``: the recipe module ``examples/recipes/<name>.py``, imported as its
    script imports its neighbours (``_loop``, ``own_env``)."""
    sys.path.insert(0, str(RECIPES))
    try:
        yield importlib.import_module
    finally:
        sys.path.remove(str(RECIPES))


def check_health(stats: Mapping[str, float], n_options: int, prefix: str = "") -> None:
    """Every option-health number of ``stats`` (keys ``prefix + name``) within its range."""
    usage = [stats[f"{prefix}option_usage/{k}"] for k in range(n_options)]
    assert math.isclose(sum(usage), 1.0, rel_tol=1e-5)
    assert 1.0 - 1e-6 <= stats[f"{prefix}effective_options"] <= n_options + 1e-6
    assert 1.0 / n_options - 1e-6 <= stats[f"{prefix}option_top_share"] <= 1.0
    assert stats[f"{prefix}option_duration"] >= 1.0
    assert stats[f"{prefix}option_run_length"] >= stats[f"{prefix}option_duration"] - 1e-6
    assert stats[f"{prefix}option_collapsed"] in (0.0, 1.0)
    assert stats[f"{prefix}option_dithering"] in (0.0, 1.0)


def test_own_env_trains_ppoc_on_discrete_and_continuous_actions(recipe):
    own_env = recipe("own_env")
    results = own_env.main(["--quick"])
    assert set(results) == {"MatchSign", "FollowCue"}
    for records in results.values():
        assert records[-1]["reward"] > records[0]["reward"] + 0.05, records
        for stats in records:
            check_health(stats, own_env.N_OPTIONS)


def test_custom_networks_are_the_agents_and_all_of_them_learn(recipe):
    custom = recipe("custom_network")
    agent = custom.custom_agent(obs_dim=1, action_dim=1)
    for part in ("intra_option_policy", "termination"):
        assert any(isinstance(m, custom.OptionGatedMLP) for m in agent.part(part).modules())
    result = custom.main(["--quick"])
    assert set(result["moved"]) == {"intra_option_policy", "termination", "critic"}
    assert all(change > 0 for change in result["moved"].values()), result["moved"]


def test_regularisers_are_on_and_alike_from_python_and_the_cli(recipe):
    regularisers = recipe("option_regularisers")
    result = regularisers.main(["--quick"])
    python, cli = result["python"], result["cli"]
    assert cli["settings"] == python["settings"]
    assert python["settings"]["deliberation_cost"] == regularisers.DELIBERATION_COST
    assert python["settings"]["termination_objective"] == "diversity"
    assert python["terms"]["loss_option_balance"] > 0
    assert python["terms"]["option_diversity"] >= 0
    metrics = cli["metrics"]
    assert metrics["train/loss_option_balance"] > 0
    coefficient = metrics["coeff/option_entropy_coeff"]
    assert regularisers.ENTROPY_END <= coefficient < regularisers.ENTROPY_START


def test_option_health_recipe_reads_health_within_its_ranges(recipe):
    health = recipe("read_option_health")
    result = health.main(["--quick"])
    for stats in result["records"]:
        check_health(stats, health.N_OPTIONS)
    check_health(result["evaluation"], health.N_OPTIONS, prefix="eval/")
    watcher = result["watcher"]
    assert bool(result["causes"]) == (watcher.streak > 0)  # the last batch's named states
    assert watcher.warned == (watcher.streak >= watcher.patience)


def test_a_recipe_runs_as_a_script():
    done = subprocess.run(
        [sys.executable, str(RECIPES / "custom_network.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "largest parameter change" in done.stdout


def test_docs_recipes_links_every_recipe_and_each_link_resolves():
    page = REPO / "docs" / "recipes.md"
    links = re.findall(r"\]\(([^)#]+)", page.read_text())
    missing = [link for link in links if not (page.parent / link).resolve().exists()]
    assert not missing, missing
    linked = {(page.parent / link).resolve() for link in links}
    assert set(RECIPES.glob("*.py")) <= linked
