"""Default TensorDict keys shared by the option modules, the value estimator and the losses.

Every module and loss takes its keys as arguments (or through ``set_keys``); these are only the
defaults, chosen to match TorchRL's names where TorchRL has one (``"action"``,
``"action_log_prob"``, ``"advantage"``, ``"value_target"``, ``"is_init"``).

Examples:
    >>> from optionrl import keys
    >>> keys.PREV_OPTION, keys.OPTION, keys.OPTION_ADVANTAGE
    ('prev_option', 'option', 'option_advantage')
"""

OBSERVATION = "observation"
#: w_{t-1}, carried across steps like a recurrent state (primer at reset, moved by step_mdp).
PREV_OPTION = "prev_option"
#: w_t, the option in force at step t.
OPTION = "option"
#: b_t ~ Bernoulli(beta(s_t, w_{t-1})), forced False where ``is_init``.
TERMINATION = "termination"
#: beta(s_t, w_{t-1}) under the behaviour policy.
TERMINATION_PROB = "termination_prob"
#: log pi_Omega(w_t | s_t) under the behaviour policy.
OPTION_LOG_PROB = "option_log_prob"
#: logits of pi_Omega(. | s_t).
OPTION_LOGITS = "option_logits"
#: Q_Omega(s_t, .) for every option, shape [*B, n_options].
OPTION_VALUES = "option_values"
ACTION = "action"
ACTION_LOG_PROB = "action_log_prob"
LOC = "loc"
SCALE = "scale"
LOGITS = "logits"
IS_INIT = "is_init"
ADVANTAGE = "advantage"
VALUE_TARGET = "value_target"
#: A_Omega(s_t, w_t) = Q_Omega(s_t, w_t) - V_Omega(s_t).
OPTION_ADVANTAGE = "option_advantage"
#: D(s), how differently the options act at s (:mod:`optionrl.objectives.diversity`).
OPTION_DIVERSITY = "option_diversity"
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
