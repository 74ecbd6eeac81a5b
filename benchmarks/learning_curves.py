"""The paper's comparison in one picture: deterministic chained success (and held grasps) against
env steps for every row of a sample-efficiency results file, from the rows' own `curve`s.

    python benchmarks/learning_curves.py [--results benchmarks/results/sample_efficiency_main.json]
                                         [--out docs/images/learning_curves.png] [--budget 300000]
                                         [--rows NAME ...]

Each curve is a run's progress evaluations on the evaluation seeds (`orchestrator/run.py`); a
fused run's starts once its three task policies exist (before that no chained episode can
succeed), a baseline's at its first evaluation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestrator.reporting import plot_curves

from ms_rcgrasp.results import read_results

HERE = Path(__file__).resolve().parent
RESULT = HERE / "results" / "sample_efficiency_main.json"
FIGURE = HERE.parent / "docs" / "images" / "learning_curves.png"


def row_label(name: str, row: dict) -> str:
    """e.g. `rl-only (pose63+rel, seed 0, 43198fc, 1500k steps)`: the commit and budget tell runs apart."""
    if not row.get("experiment"):
        return name
    return (f"{row['experiment']} ({row['policy_variant']}, seed {row['seed']}, {row.get('commit', '?')}, "
            f"{row['env_steps'] // 1000}k steps)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=RESULT)
    parser.add_argument("--out", type=Path, default=FIGURE)
    parser.add_argument("--budget", type=int, default=300_000, help="the budget line drawn (0: none)")
    parser.add_argument("--rows", nargs="+", metavar="NAME", help="only these rows (default: every row with a curve)")
    args = parser.parse_args()
    rows = read_results(args.results).get("rows", {})
    if args.rows:
        missing = sorted(set(args.rows) - set(rows))
        if missing:
            raise SystemExit(f"{args.results}: no rows {missing}; it has {sorted(rows)}")
        rows = {name: rows[name] for name in args.rows}
    curves = {row_label(name, row): row["curve"] for name, row in sorted(rows.items()) if row.get("curve")}
    if not curves:
        raise SystemExit(f"{args.results}: no row has a curve (rows from runs before progress evaluation have none)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    plot_curves(curves, args.out, budget=args.budget or None)
    print(f"{args.out}: {len(curves)} curves")


if __name__ == "__main__":
    main()
