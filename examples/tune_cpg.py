"""Evolutionary tuning of the CPG parameters with CMA-ES (paper Sec. III, the "GP" tuning step).

Searches (tau_r, tau_a, b, a, w_tail_to_head, w_head_to_tail, A) of the Matsuoka network for the
open-loop soft snake with all tonic inputs 1 and K_f = 1, maximising the paper's fitness

    F = a_1 |v_d(T)| - a_2 |theta_d(T)| + a_3 |s_d(T)|,   a = (40, 100, 50),  T = 6.4 s,

where, measured on the head at t = T: v_d is the velocity along the initial heading (+x),
theta_d the heading deviation from the initial heading and s_d the distance travelled along the
initial heading line (all instantaneous, as the paper states). CMA-ES (``cma``) searches the
logarithms of the parameters inside box bounds. Candidates violating the oscillation conditions
(``optionrl_envs.cpg.oscillation_slacks``) are not simulated: they get a penalty cost above every
feasible cost, growing with the size of the violation. Rollouts that diverge are penalised the
same way.

Outputs in ``--out`` (default ``outputs/tune_cpg``): ``metrics.json`` (best parameters, their
fitness next to Table I's fitness under the same rollout, per-generation history) and
``fig_fitness.png`` (fitness vs generation).

Usage: ``python examples/tune_cpg.py [--out DIR] [--quick] [--generations N] [--popsize P]``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import cma
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from _common import FigureScriptParser

from optionrl_envs.cpg import TABLE_I, MatsuokaParams, oscillation_slacks
from optionrl_envs.snake import SnakeConfig, SnakeSim, build_model

# Tuned fields of MatsuokaParams and their search box (natural units; searched in log space).
BOUNDS: dict[str, tuple[float, float]] = {
    "tau_r": (0.05, 2.0),
    "tau_a": (0.05, 2.0),
    "self_inhibition": (0.5, 20.0),
    "mutual_inhibition": (0.5, 10.0),
    "w_tail_to_head": (0.01, 20.0),
    "w_head_to_tail": (0.01, 20.0),
    "amplitude": (0.5, 10.0),
}
TUNED = tuple(BOUNDS)
# Cost of a rejected candidate: above any feasible cost -F (|F| stays far below this for any
# physical rollout), plus the size of the violation so CMA-ES is led back to feasibility.
PENALTY = 1.0e4
MEASURES = ("v_d", "theta_d", "s_d")

PopulationFitness = Callable[[Sequence[MatsuokaParams]], np.ndarray]
"""Fitness interface: a list of candidate parameter sets -> F per candidate (higher is better,
NaN for a failed rollout). Inject any such callable into :func:`tune`."""


@dataclasses.dataclass(frozen=True)
class FitnessWeights:
    """Coefficients a_1, a_2, a_3 of the paper's fitness and the evaluation time T (s)."""

    velocity: float = 40.0
    heading: float = 100.0
    distance: float = 50.0
    duration: float = 6.4


def locomotion_fitness(
    v_d: np.ndarray, theta_d: np.ndarray, s_d: np.ndarray, w: FitnessWeights
) -> np.ndarray:
    """F = a_1 |v_d| - a_2 |theta_d| + a_3 |s_d| (paper Sec. III fitness), elementwise."""
    return w.velocity * np.abs(v_d) - w.heading * np.abs(theta_d) + w.distance * np.abs(s_d)


class SnakeFitness:
    """Open-loop rollouts of the MuJoCo snake (``optionrl_envs.snake.SnakeSim``), tonic inputs 1,
    K_f = 1.

    A ``SnakeSim`` drives all its snakes with one ``MatsuokaParams``, so each candidate runs in
    its own single-snake simulator; the MuJoCo model is built once and shared.
    """

    def __init__(self, config: SnakeConfig | None = None, weights: FitnessWeights | None = None):
        self.config = config or SnakeConfig()
        self.weights = weights or FitnessWeights()
        self.n_steps = round(self.weights.duration / self.config.control_timestep)
        if self.n_steps < 1 or not np.isclose(
            self.n_steps * self.config.control_timestep, self.weights.duration
        ):
            raise ValueError(
                f"duration {self.weights.duration} s must be a whole number of control steps of "
                f"{self.config.control_timestep} s."
            )
        self.model = build_model(self.config)

    def measure(self, params: MatsuokaParams) -> tuple[float, float, float]:
        """(v_d(T), theta_d(T), s_d(T)) of the head; NaNs if the simulation diverged."""
        sim = SnakeSim(self.config, models=[self.model], cpg_params=params)
        start = sim.sensors()
        tonic = np.ones((1, 2 * self.config.n_links))
        kf = np.ones(1)
        for _ in range(self.n_steps):
            sim.begin_step(None, kf, tonic=tonic)
            sim.step_physics()
            if sim.end_step().any():
                return (float("nan"),) * 3
        end = sim.sensors()
        theta = end["heading"][0, 0] - start["heading"][0, 0]
        theta = float(np.angle(np.exp(1j * theta)))  # wrapped to (-pi, pi]
        v_d = float(end["head_velocity"][0, 0])
        s_d = float(end["head_position"][0, 0] - start["head_position"][0, 0])
        return v_d, theta, s_d

    def __call__(self, population: Sequence[MatsuokaParams]) -> np.ndarray:
        measured = np.array([self.measure(p) for p in population]).reshape(-1, 3)
        return locomotion_fitness(*measured.T, self.weights)


def params_from_vector(x: np.ndarray, template: MatsuokaParams = TABLE_I) -> MatsuokaParams:
    """Parameters from a log-space search vector (order ``TUNED``); not checked for oscillation."""
    values = {name: float(np.exp(v)) for name, v in zip(TUNED, x, strict=True)}
    return dataclasses.replace(template, allow_non_oscillating=True, **values)


def vector_from_params(p: MatsuokaParams) -> np.ndarray:
    """Log-space search vector (order ``TUNED``) of ``p``."""
    return np.log([getattr(p, name) for name in TUNED])


def violation(p: MatsuokaParams) -> float:
    """Total violation of the oscillation conditions (0 if they hold)."""
    return float(sum(max(0.0, -slack) for slack in oscillation_slacks(p)))


def costs(population: Sequence[MatsuokaParams], fitness: PopulationFitness) -> np.ndarray:
    """CMA-ES costs: -F for valid candidates; PENALTY (+ violation) for rejected or failed ones.

    Only candidates that satisfy the oscillation conditions are passed to ``fitness``.
    """
    viol = np.array([violation(p) for p in population])
    # Boundary cases (slack exactly 0) are rejected too: the conditions are strict.
    valid = np.array([min(oscillation_slacks(p)) > 0.0 for p in population])
    out = PENALTY + viol
    if valid.any():
        f = np.asarray(fitness([p for p, ok in zip(population, valid, strict=True) if ok]))
        out[valid] = np.where(np.isfinite(f), -f, PENALTY)
    return out


@dataclasses.dataclass
class TuneResult:
    best: MatsuokaParams
    best_fitness: float
    history: list[dict]


def tune(
    fitness: PopulationFitness,
    start: MatsuokaParams,
    generations: int,
    popsize: int,
    sigma0: float = 0.5,
    seed: int = 1,
) -> TuneResult:
    """Run CMA-ES for ``generations`` generations of ``popsize`` from ``start``.

    ``sigma0`` is the initial step in log-parameter units (0.5 = a factor e^0.5 ~ 1.65).
    """
    if generations < 1 or popsize < 2:
        raise ValueError(f"need generations >= 1 and popsize >= 2, got {generations}, {popsize}.")
    if seed < 1:
        raise ValueError(f"seed must be >= 1 (cma treats 0 as 'random'), got {seed}.")
    lo, hi = np.log(np.array(list(BOUNDS.values()))).T
    x0 = np.clip(vector_from_params(start), lo, hi)
    es = cma.CMAEvolutionStrategy(
        x0, sigma0, {"popsize": popsize, "seed": seed, "bounds": [lo, hi], "verbose": -9}
    )
    best_x, best_cost, history = x0, np.inf, []
    for gen in range(generations):
        xs = es.ask()
        population = [params_from_vector(x, start) for x in xs]
        c = costs(population, fitness)
        es.tell(xs, c.tolist())
        feasible = c < PENALTY
        k = int(np.argmin(c))
        if c[k] < best_cost:
            best_cost, best_x = float(c[k]), np.array(xs[k])
        history.append(
            {
                "generation": gen,
                "best_fitness": float(-c[feasible].min()) if feasible.any() else None,
                "mean_fitness": float(-c[feasible].mean()) if feasible.any() else None,
                "best_so_far": -best_cost if best_cost < PENALTY else None,
                "rejected": int((~feasible).sum()),
            }
        )
    best = dataclasses.replace(params_from_vector(best_x, start), allow_non_oscillating=False)
    return TuneResult(best, -best_cost, history)


def plot_history(history: list[dict], table_i_fitness: float, path: Path) -> None:
    gens = [h["generation"] for h in history]

    def series(key: str) -> list[float]:
        return [np.nan if h[key] is None else h[key] for h in history]

    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    ax.plot(gens, series("best_so_far"), "-", color="C0", lw=2, label="best so far")
    ax.plot(gens, series("best_fitness"), "o", color="C0", ms=4, label="generation best")
    ax.plot(gens, series("mean_fitness"), "--", color="C2", label="generation mean (feasible)")
    ax.axhline(table_i_fitness, color="C3", ls=":", label=f"Table I: {table_i_fitness:.2f}")
    ax.set_xlabel("CMA-ES generation")
    ax.set_ylabel(r"fitness $F = 40|v_d| - 100|\theta_d| + 50|s_d|$")
    ax.set_title("CPG parameter tuning (open-loop snake, tonic inputs 1)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    parser = FigureScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/tune_cpg"))
    parser.add_argument("--quick", action="store_true", help="popsize 4, 2 generations, T = 0.5 s")
    parser.add_argument("--generations", type=int, default=25)
    parser.add_argument("--popsize", type=int, default=10)
    parser.add_argument("--sigma0", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--start",
        choices=("center", "table1"),
        default="center",
        help="initial mean: geometric centre of the search box, or Table I",
    )
    args = parser.parse_args(argv)
    weights = FitnessWeights(duration=0.5) if args.quick else FitnessWeights()
    generations, popsize = (2, 4) if args.quick else (args.generations, args.popsize)
    if args.start == "table1":
        start = TABLE_I
    else:
        centre = {name: float(np.sqrt(lo * hi)) for name, (lo, hi) in BOUNDS.items()}
        start = dataclasses.replace(TABLE_I, **centre)
    args.out.mkdir(parents=True, exist_ok=True)

    fitness = SnakeFitness(weights=weights)
    table_i_fitness = float(fitness([TABLE_I])[0])
    result = tune(fitness, start, generations, popsize, args.sigma0, args.seed)
    plot_history(result.history, table_i_fitness, args.out / "fig_fitness.png")
    metrics = {
        "best_params": {name: getattr(result.best, name) for name in TUNED},
        "best_fitness": result.best_fitness,
        "table_i_fitness": table_i_fitness,
        "table_i_params": {name: getattr(TABLE_I, name) for name in TUNED},
        "best_measured": dict(zip(MEASURES, fitness.measure(result.best), strict=True)),
        "table_i_measured": dict(zip(MEASURES, fitness.measure(TABLE_I), strict=True)),
        "history": result.history,
        "settings": {
            "generations": generations,
            "popsize": popsize,
            "sigma0": args.sigma0,
            "seed": args.seed,
            "start": args.start,
            "duration_s": weights.duration,
            "weights": [weights.velocity, weights.heading, weights.distance],
        },
    }
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(json.dumps({k: metrics[k] for k in ("best_params", "best_fitness", "table_i_fitness")}))
    return metrics


if __name__ == "__main__":
    main()
