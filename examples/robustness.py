"""What domain randomisation buys: held-out physics, policies side by side (paper Sec. V-C, VI).

Reads the ``metrics.json`` that ``optionrl-eval ... scenario=heldout_physics`` wrote for each
policy (e.g. one trained with Table II randomisation and one trained on the nominal snake only)
and draws, per physics variant (Table II bounds and beyond), the success rate and the mean COM
speed of every policy as grouped horizontal bars. ``metrics.json`` here holds the same numbers
per label and variant, and the mean success over the non-nominal variants.

    optionrl-eval checkpoint=A.pt scenario=heldout_physics output=evals/dr/metrics.json
    optionrl-eval checkpoint=B.pt scenario=heldout_physics output=evals/nodr/metrics.json
    python examples/robustness.py --metrics evals/dr/metrics.json evals/nodr/metrics.json \\
        --labels "Table II DR" "no DR" --out docs/figures/robustness
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from _common import make_parser, save_figure, write_metrics

QUANTITIES = {"success_rate": "success rate", "speed_mps": "mean COM speed (m/s)"}


def variants_of(metrics: dict[str, float]) -> list[str]:
    """Variant names in the order the evaluator wrote them (``<variant>/all/success_rate``)."""
    return [k.split("/")[0] for k in metrics if k.endswith("/all/success_rate")]


def load(paths: list[Path], labels: list[str]) -> tuple[list[str], dict[str, dict[str, float]]]:
    """The variants shared by every file, and ``{label: metrics}``; clear errors otherwise."""
    if len(paths) != len(labels):
        raise SystemExit(f"got {len(paths)} metrics files but {len(labels)} labels")
    runs = {}
    for path, label in zip(paths, labels, strict=True):
        try:
            runs[label] = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise SystemExit(f"cannot read {path}: {err}") from err
        if not variants_of(runs[label]):
            raise SystemExit(
                f"{path} has no '<variant>/all/success_rate': not a heldout_physics run"
            )
    variants = [
        v for v in variants_of(runs[labels[0]]) if all(v in variants_of(m) for m in runs.values())
    ]
    return variants, runs


def plot(variants: list[str], runs: dict[str, dict[str, float]]) -> plt.Figure:
    fig, axes = plt.subplots(1, 2, figsize=(9, 0.45 * len(variants) * len(runs) + 1.5), sharey=True)
    height = 0.8 / len(runs)
    rows = np.arange(len(variants))
    for ax, (quantity, label) in zip(axes, QUANTITIES.items(), strict=True):
        for k, (name, metrics) in enumerate(runs.items()):
            values = [metrics[f"{v}/all/{quantity}"] for v in variants]
            ax.barh(rows + (k - (len(runs) - 1) / 2) * height, values, height, label=name)
        ax.set(xlabel=label)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set(xlim=(0, 1), yticks=rows, yticklabels=variants)
    axes[0].invert_yaxis()
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle("held-out physics (DR off, exact values; Table II bounds and beyond)")
    return fig


def main(argv: list[str] | None = None) -> dict:
    parser = make_parser("robustness", __doc__.splitlines()[0], quick=False)  # reads metrics only
    parser.add_argument("--metrics", type=Path, nargs="+", required=True)
    parser.add_argument("--labels", nargs="+", required=True)
    args = parser.parse_args(argv)
    variants, runs = load(args.metrics, args.labels)
    save_figure(plot(variants, runs), args.out / "robustness.png")
    summary = {
        label: {
            "per_variant": {v: {q: metrics[f"{v}/all/{q}"] for q in QUANTITIES} for v in variants},
            "mean_success_off_nominal": float(
                np.mean([metrics[f"{v}/all/success_rate"] for v in variants if v != "nominal"])
            ),
        }
        for label, metrics in runs.items()
    }
    write_metrics(args.out / "metrics.json", summary)
    for label, s in summary.items():
        rate = s["mean_success_off_nominal"]
        print(f"{label}: mean success over the off-nominal variants {rate:.3f}")
    return summary


if __name__ == "__main__":
    main()
