"""Matsuoka CPG network of the soft snake (paper Sec. III, eq. (1), Table I)."""

from optionrl_envs.cpg.decoder import decode_action
from optionrl_envs.cpg.network import (
    MatsuokaNetwork,
    chain_coupling_matrix,
    eq1_matrix,
    min_stable_kf,
)
from optionrl_envs.cpg.params import (
    TABLE_I,
    MatsuokaParams,
    oscillation_slacks,
    oscillation_violation,
)

__all__ = [
    "TABLE_I",
    "MatsuokaNetwork",
    "MatsuokaParams",
    "chain_coupling_matrix",
    "decode_action",
    "eq1_matrix",
    "min_stable_kf",
    "oscillation_slacks",
    "oscillation_violation",
]
