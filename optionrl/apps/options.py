"""The option table of a run: how many options, and the feature each writes to the env.

One object instead of three settings that had to agree by hand: with ``env.option_features``
(e.g. the snake's K_f per option, written to its ``kf`` action) the number of options is the
number of features, and ``algo.n_options`` may be left null (or must agree); without features
``algo.n_options`` gives it, null meaning :data:`DEFAULT_N_OPTIONS`. A stage names its fixed
option by feature value (``fixed_option_feature``), resolved against the same table.
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig, open_dict

from optionrl.apps.algorithms import OPTION_ALGORITHMS
from optionrl.apps.schema import ConfigError

#: Options of an option algorithm on an env without an option feature table.
DEFAULT_N_OPTIONS = 4


@dataclass(frozen=True)
class OptionTable:
    """The options of a run: how many, and the feature each writes to the env (if any)."""

    n_options: int
    features: tuple[float, ...] | None = None
    feature_key: str | None = None

    @classmethod
    def from_config(cls, cfg: DictConfig) -> OptionTable | None:
        """The table of ``cfg`` (None for a flat algorithm); a ``ConfigError`` naming the keys
        when ``algo.n_options`` and ``env.option_features`` disagree."""
        if cfg.algo.name not in OPTION_ALGORITHMS:
            return None
        features = cfg.env.get("option_features")
        requested = cfg.algo.get("n_options")
        if features is None:
            n_options = DEFAULT_N_OPTIONS if requested is None else int(requested)
            return cls(n_options, None, None)
        features = tuple(float(f) for f in features)
        if requested is not None and int(requested) != len(features):
            raise ConfigError(
                f"algo.n_options={requested} but env.option_features has {len(features)} "
                f"entries {list(features)}; one option per feature: drop algo.n_options (it "
                "follows from the features) or change env.option_features"
            )
        return cls(len(features), features, cfg.env.get("option_feature_key"))


def with_option_count(cfg: DictConfig) -> DictConfig:
    """``cfg`` with ``algo.n_options`` set from its option table (checked), so that the saved
    config records the number of options whichever way it was given."""
    table = OptionTable.from_config(cfg)
    if table is not None:
        with open_dict(cfg):
            cfg.algo.n_options = table.n_options
    return cfg
