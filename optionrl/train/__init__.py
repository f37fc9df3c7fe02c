"""Training machinery behind the apps: the loop, checkpoints, diagnostics, task hooks, loggers.

Public API::

    Trainer, TrainSettings, evaluate          # optionrl.train.trainer, .settings, .evaluation
    OptimizerSettings                         # optionrl.train.settings (TrainSettings.optimizer)
    Algorithm                                 # optionrl.train.algorithm (built from a config
                                              # by optionrl.apps.algorithms)
    save_checkpoint, load_checkpoint, CheckpointError
    episode_stats, option_stats
    collect_task_state, restore_task_state, task_metrics
    make_logger, read_csv_scalar
"""

from optionrl.train.algorithm import Algorithm
from optionrl.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from optionrl.train.diagnostics import episode_stats, option_stats
from optionrl.train.evaluation import evaluate
from optionrl.train.loggers import make_logger, read_csv_scalar
from optionrl.train.settings import OptimizerSettings, TrainSettings
from optionrl.train.task_hooks import collect_task_state, restore_task_state, task_metrics
from optionrl.train.trainer import Trainer

__all__ = [
    "Algorithm",
    "CheckpointError",
    "OptimizerSettings",
    "TrainSettings",
    "Trainer",
    "collect_task_state",
    "episode_stats",
    "evaluate",
    "load_checkpoint",
    "make_logger",
    "option_stats",
    "read_csv_scalar",
    "restore_task_state",
    "save_checkpoint",
    "task_metrics",
]
