"""Four Rooms termination maps: where each option of option-critic ends (Bacon et al. 2017,
Fig. 3), and the hallway rule of docs/option_health.md.

Trains ``experiment=four_rooms_oc`` (4 options; ``--overrides`` adds an arm's settings) for each
of ``--seeds`` with the budget of ``examples/four_rooms.py`` (the goal moves after
``--goal-change-every`` episodes), in ``--root/<arm>/seed=<s>`` (an existing run there is
continued, ``resume=auto``), then reads beta(s, w) of the last checkpoint at every open cell s
(the tabular one-hot observation) for every option w. Writes into ``--out/<arm>``:

- ``termination_maps.png``: one row per seed, one panel per option, beta(s, w) on the grid
  (walls blank), the hallway cells outlined;
- ``metrics.json``: per seed and option the mean beta over the *hallway region* (the four
  doorway cells and their open neighbours) and over the other open cells, the largest gap
  (region - other) over the options, and the rule's verdict per seed: termination
  *concentrates near the hallways* if, for at least one option, the region's mean exceeds the
  other cells' mean by at least :data:`HALLWAY_MARGIN` (docs/option_health.md, decision rules).

    python examples/four_rooms_termination.py --root outputs/four_rooms_termination \
        --out docs/figures/option_health/four_rooms
    python examples/four_rooms_termination.py --quick    # seconds, for tests
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from _common import FigureScriptParser, save_figure, write_metrics
from _runs import run_dir_override

from optionrl.apps.experiment import load_policy
from optionrl.apps.train import compose_config, run
from optionrl_envs.four_rooms import LAYOUT, parse_layout

EXPERIMENT = "four_rooms_oc"
#: The rule's margin (docs/option_health.md, changed 2026-12-25): the hallway region's mean beta
#: must exceed the other cells' by at least this much for at least one option.
HALLWAY_MARGIN = 0.1


def hallway_region(layout: str = LAYOUT) -> tuple[np.ndarray, np.ndarray]:
    """(doorway mask, region mask) over the [H, W] grid: a doorway is an open cell with walls on
    both sides along one axis; the region is the doorways and their open 4-neighbours."""
    open_mask = parse_layout(layout)[0].numpy()
    padded = np.pad(open_mask, 1, constant_values=False)
    up, down = ~padded[:-2, 1:-1], ~padded[2:, 1:-1]
    left, right = ~padded[1:-1, :-2], ~padded[1:-1, 2:]
    doorways = open_mask & ((up & down) | (left & right))
    near = doorways.copy()
    near[1:, :] |= doorways[:-1, :]
    near[:-1, :] |= doorways[1:, :]
    near[:, 1:] |= doorways[:, :-1]
    near[:, :-1] |= doorways[:, 1:]
    return doorways, near & open_mask


def termination_maps(checkpoint: Path) -> np.ndarray:
    """beta(s, w) of a checkpoint's agent on the grid: [K, H, W], NaN on walls."""
    experiment, _ = load_policy(checkpoint)
    try:
        agent = experiment.algorithm.agent
        open_mask, cell_index = parse_layout()
        n_cells = int(open_mask.sum())
        cells = torch.eye(n_cells)
        maps = np.full((agent.n_options, *open_mask.shape), np.nan)
        with torch.no_grad():
            for w in range(agent.n_options):
                option = torch.full((n_cells,), w, dtype=torch.int64)
                beta = agent.termination.prob([cells], option).numpy()
                maps[w][open_mask.numpy()] = beta[cell_index[open_mask].numpy()]
    finally:
        experiment.close()
    return maps


def hallway_means(maps: np.ndarray) -> list[dict[str, float]]:
    """Per option: mean beta over the hallway region and over the other open cells."""
    _, region = hallway_region()
    open_mask = parse_layout()[0].numpy()
    return [
        {
            "hallway_region": float(np.mean(m[region])),
            "other_cells": float(np.mean(m[open_mask & ~region])),
        }
        for m in maps
    ]


def plot_maps(per_seed: dict[int, np.ndarray], path: Path, title: str) -> None:
    doorways, _ = hallway_region()
    seeds = sorted(per_seed)
    n_options = per_seed[seeds[0]].shape[0]
    fig, grid = plt.subplots(
        len(seeds),
        n_options + 1,  # (the last column holds the colour bar)
        figsize=(2.4 * n_options + 0.8, 2.4 * len(seeds)),
        squeeze=False,
        gridspec_kw={"width_ratios": [1.0] * n_options + [0.08]},
    )
    axes = [row[:n_options] for row in grid]
    for row in grid[1:]:
        row[n_options].axis("off")
    image = None
    for row, seed in enumerate(seeds):
        for w in range(n_options):
            ax = axes[row][w]
            image = ax.imshow(per_seed[seed][w], vmin=0.0, vmax=1.0, cmap="viridis")
            for r, c in zip(*np.nonzero(doorways), strict=True):
                ax.add_patch(plt.Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, ec="w", lw=1.5))
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(f"option {w}", fontsize=9)
            if w == 0:
                ax.set_ylabel(f"seed {seed}", fontsize=9)
    fig.colorbar(image, cax=grid[0][n_options], label="beta(s, w)")
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = FigureScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("outputs/four_rooms_termination"))
    parser.add_argument("--out", type=Path, help="figure and metrics (default: --root)")
    parser.add_argument("--arm", default="oc", help="name of the arm (its folder under --out)")
    parser.add_argument("--overrides", nargs="*", default=[], help="the arm's CLI overrides")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--frames", type=int, default=150_000)
    parser.add_argument("--goal-change-every", type=int, default=1000)
    parser.add_argument("--quick", action="store_true", help="tiny budget (for tests)")
    args = parser.parse_args(argv)
    frames, change, max_steps = args.frames, args.goal_change_every, 500
    if args.quick:
        frames, change, max_steps = 1024, 10, 100
    out = (args.out or args.root) / args.arm
    per_seed: dict[int, np.ndarray] = {}
    metrics: dict = {"arm": args.arm, "overrides": args.overrides, "frames": frames, "seeds": {}}
    for seed in args.seeds:
        run_dir = args.root / args.arm / f"seed={seed}"
        cfg = compose_config(
            [
                f"experiment={EXPERIMENT}",
                run_dir_override(run_dir),
                f"seed={seed}",
                f"total_frames={frames}",
                f"env.factory.goal_change_every={change}",
                f"env.factory.max_steps={max_steps}",
                "progress_bar=false",
                "resume=auto",
                *args.overrides,
            ]
        )
        run(cfg)
        per_seed[seed] = termination_maps(run_dir / "checkpoints" / "last.pt")
        means = hallway_means(per_seed[seed])
        margin = max(m["hallway_region"] - m["other_cells"] for m in means)
        metrics["seeds"][str(seed)] = {
            "per_option": means,
            "largest_margin": margin,
            "concentrates_near_hallways": margin >= HALLWAY_MARGIN,
        }
    concentrated = [v["concentrates_near_hallways"] for v in metrics["seeds"].values()]
    metrics["seeds_concentrating"] = f"{sum(concentrated)} of {len(concentrated)}"
    title = f"Four Rooms, {EXPERIMENT} ({args.arm}), {frames:,} frames; hallways outlined"
    if args.quick:
        title += " (--quick: too short to mean anything)"
    plot_maps(per_seed, out / "termination_maps.png", title)
    write_metrics(out / "metrics.json", metrics)
    written = json.loads((out / "metrics.json").read_text())
    print(json.dumps(written, indent=2))
    return written


if __name__ == "__main__":
    main()
