"""What a run leaves behind besides checkpoints: metrics (CSV as the paper plots them, and
TensorBoard), the paper's plots and the markdown report."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ms_rcgrasp.rl.variants import variant_label  # noqa: E402
from ms_rcgrasp.tasks import CHAINED_ENV_ID  # noqa: E402

if TYPE_CHECKING:
    from .config import OrchestratorConfig
    from .run_state import RunState

CSV_FIELDS = ("total_steps", "phase", "task", "stage", "task_steps", "episodes", "return", "length", "success_rate",
              "reward_env", "reward_gail", "demo_action_error", "lag_mean", "env_steps_per_s", "curriculum_progress",
              "curriculum_success_rate")
STAGE_COLOURS = {"gail": "tab:red", "gail+rl": "tab:green", "rl+step": "tab:blue", "whole": "tab:gray",
                 "gail-only": "tab:red", "rl-only": "tab:blue"}


class MetricsLog:
    """A CSV row every `every` env steps (and at every stage switch); TensorBoard every update."""

    def __init__(self, run_dir: Path, every: int):
        from torch.utils.tensorboard import SummaryWriter

        self.path = run_dir / "metrics.csv"
        self.every = every
        self.next_row = every
        if self.path.exists():
            rows = read_rows(self.path)
            self.next_row = (int(rows[-1]["total_steps"]) // every + 1) * every if rows else every
        else:
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerow(CSV_FIELDS)
        self.tensorboard = SummaryWriter(str(run_dir / "tensorboard"))

    def record(self, total_steps: int, phase: str, task: int, stage: str, task_steps: int, stats: dict,
               force: bool = False) -> None:
        for name, value in stats.items():
            if isinstance(value, (int, float)):
                self.tensorboard.add_scalar(f"task{task}/{name}", value, total_steps)
        if total_steps < self.next_row and not force:
            return
        self.next_row = (total_steps // self.every + 1) * self.every
        row = [total_steps, phase, task, stage, task_steps, stats.get("episodes", 0), stats.get("episode/return", ""),
               stats.get("episode/length", ""), stats.get("episode/success_rate", ""), stats.get("reward/env", ""),
               stats.get("reward/gail", ""), stats.get("policy/demo_action_error", ""), stats.get("lag/mean", ""),
               stats.get("time/env_steps_per_s", ""), stats.get("curriculum/progress", ""),
               stats.get("curriculum/success_rate", "")]
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow(row)

    def truncate(self, total_steps: int) -> None:
        """Drop rows after a checkpoint (on resume: that work is redone)."""
        rows = [r for r in read_rows(self.path) if int(r["total_steps"]) <= total_steps]
        with open(self.path, "w", newline="") as f:
            writer = csv.DictWriter(f, CSV_FIELDS, restval="")  # rows of a file written before a column existed
            writer.writeheader()
            writer.writerows(rows)
        self.next_row = (total_steps // self.every + 1) * self.every

    def close(self) -> None:
        self.tensorboard.close()


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


PLOTS = {"reward": ("return", "average cumulative reward per episode"),
         "steps": ("length", "average steps per episode"),
         "success": ("success_rate", "success rate (last 100 episodes)")}
CHAINED_PHASES = ("whole", "baseline")
"""phases whose episodes are the whole chained grasp (every task's rows show the same episodes)"""


def plot_panels(rows: list[dict]) -> list[tuple[str, list[dict]]]:
    """(title, rows) of each panel: every task's own stages, then the chained grasp if any."""
    panels = [(f"task {t}", [r for r in rows if int(r["task"]) == t and r["phase"] not in CHAINED_PHASES])
              for t in sorted({int(r["task"]) for r in rows if r["phase"] not in CHAINED_PHASES})]
    chained = list({r["total_steps"]: r for r in rows if r["phase"] in CHAINED_PHASES}.values())  # one row per update
    if chained:
        panels.append(("whole motion" if chained[0]["phase"] == "whole" else "undivided motion", chained))
    return panels


def plot(run_dir: Path) -> list[Path]:
    """The paper's figures: average cumulative reward per episode, average steps per episode and
    success rate, one PNG each, with a panel per task for its own stages (stages coloured) and one
    more for the chained grasp of the whole-motion stage (or a baseline) when the run had one: its
    episodes are the whole motion's, so on a task's axis they would read as that task's."""
    rows = [r for r in read_rows(run_dir / "metrics.csv") if r["return"] != ""]
    if not rows:
        return []
    panels = plot_panels(rows)
    made = []
    for name, (key, label) in PLOTS.items():
        fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.6 * len(panels)), squeeze=False, sharex=True)
        for ax, (title, mine) in zip(axes[:, 0], panels):
            for stage in dict.fromkeys(r["stage"] for r in mine):
                part = [r for r in mine if r["stage"] == stage]
                ax.plot([int(r["total_steps"]) for r in part], [float(r[key]) for r in part], ".-",
                        color=STAGE_COLOURS.get(stage, "black"), label=stage)
            ax.set_ylabel(title)
            ax.legend(loc="best", fontsize=7)
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel("env steps")
        fig.suptitle(label)
        fig.tight_layout()
        path = run_dir / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        made.append(path)
    return made


CURVE_TITLE = "deterministic chained success (evaluation seeds) against env steps"


def learning_curve(progress: list[dict], chained_env: str) -> list[list[float | None]]:
    """[env steps, success rate, hold rate] of the progress evaluations on the chained env: the
    run's learning curve (a fused run's starts once its three policies exist)."""
    return [[r["total_steps"], r["success_rate"], r["hold_rate"]] for r in progress if r["env"] == chained_env]


def first_reaching(curve: list[list[float | None]], rate: float) -> int | None:
    """The first env step at which a curve's success rate reached `rate` (None: never)."""
    return next((int(steps) for steps, success, _ in curve if success >= rate), None)


def plot_curves(curves: dict[str, list[list[float | None]]], path: Path, title: str = CURVE_TITLE,
                budget: int | None = None) -> Path:
    """Success (solid) and held grasps (dashed: successes whose hold test carried the cup) per
    curve, one colour each: a run's own report, or the README's comparison of experiments."""
    fig, ax = plt.subplots(figsize=(7, 3.2 + 0.12 * len(curves)))
    for i, (label, curve) in enumerate(curves.items()):
        colour = f"C{i}"
        steps = [c[0] for c in curve]
        ax.plot(steps, [c[1] for c in curve], ".-", color=colour, label=f"{label}: success")
        ax.plot(steps, [c[1] * (c[2] or 0.0) for c in curve], "--", color=colour, alpha=0.7, label=f"{label}: held")
    if budget:
        ax.axvline(budget, color="gray", lw=0.8, ls=":")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("env steps")
    ax.set_ylabel("rate")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=7)  # below: never over a curve
    ax.set_title(title, fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _per_task(evaluation: dict) -> str:
    """`; per task 50.1 / 25.3 / 13.0` for a chained evaluation (older ones have no per-task steps)."""
    steps = evaluation.get("mean_success_task_steps")
    return f"; per task {' / '.join(f'{s:.1f}' for s in steps)}" if steps and len(steps) > 1 else ""


def _counts_by_task(counts: dict[str, dict[str, int]]) -> str:
    """`{"1": {"timeout": 2}, "2": {...}}` as "task 1: 2 timeout; task 2: ..."."""
    return "; ".join(f"task {t}: " + ", ".join(f"{n} {k}" for k, n in by_value.items()) for t, by_value in counts.items())


def write_report(run_dir: Path, title: str, switches: list[dict], evaluation: dict | None, notes: list[str],
                 plots: list[Path], before_whole: dict | None = None, variant: str | None = None) -> Path:
    lines = [f"# {title}", ""]
    if variant:
        lines += [f"Policy variant: **{variant}**", ""]
    lines += ["## Stage switches", "", "| total env steps | phase | task | from | to | task env steps | metric | value | threshold |",
              "|---|---|---|---|---|---|---|---|---|"]
    for s in switches:
        lines.append(f"| {s['total_steps']} | {s['phase']} | {s['task']} | {s['source']} | {s['target']} | "
                     f"{s['task_steps']} | {s['metric']} | {s['value']:.3f} | {s['threshold']:.3f} |")
    lines += ["", "## Final evaluation", ""]
    if evaluation:
        lines += [f"- episodes: {evaluation['episodes']} seeded episodes of `{evaluation['env']}`",
                  f"- success rate: **{evaluation['success_rate']:.1%}**",
                  f"- mean steps per episode: {evaluation['mean_steps']:.1f} (successful: "
                  f"{evaluation['mean_success_steps']:.1f}{_per_task(evaluation)}); the demos' mean: "
                  f"{evaluation['demo_mean_steps']:.1f}",
                  f"- tasks completed per episode: {evaluation['mean_tasks_completed']:.2f} of 3"]
        if evaluation.get("hold_rate") is not None:  # the lift after each success (runs before it have none)
            lines.append(f"- hold rate: {evaluation['hold_rate']:.1%} of the successful grasps carried the cup through "
                         f"the scripted 5 cm lift ({evaluation['held']} of {evaluation['hold_tested']})")
        if "outcomes" in evaluation:  # runs evaluated before outcomes were tallied have none
            ended = ", ".join(f"{n} {k}" for k, n in evaluation["outcomes"].items() if n)
            lines.append(f"- how the episodes ended: {ended}")
        # runs evaluated before these were tallied have none
        for key, heading in (("failures_by_task", "where the failures were"),
                             ("timeouts_by_task", "why the timeouts ran out of steps")):
            if evaluation.get(key):
                lines.append(f"- {heading}: {_counts_by_task(evaluation[key])}")
        if before_whole:
            lines.append(f"- before the whole-motion stage (the per-task policies chained, first "
                         f"{before_whole['episodes']} of these seeds): {before_whole['success_rate']:.1%} success, "
                         f"{before_whole['mean_steps']:.1f} steps per episode")
    else:
        lines.append("not evaluated yet")
    lines += ["", "## Notes", ""] + [f"- {n}" for n in notes] + [""]
    if plots:
        lines += ["## Plots", ""]
        for path in plots:
            what = (f"{CURVE_TITLE}; dashed: the successes whose hold test carried the cup" if path.stem == "curve" else
                    f"{PLOTS[path.stem][1]}, per task for its own stages, the chained grasp in its own panel")
            lines += [f"- [{path.name}]({path.name}): {what}", "", f"![{path.stem}]({path.name})", ""]
    path = run_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_run_report(run_dir: Path, config: OrchestratorConfig, state: RunState, provenance: str) -> Path:
    """A finished run's `report.md`: its plots, its learning curve, switches, evaluations and notes."""
    plots = plot(run_dir)
    curve = learning_curve(state.progress, CHAINED_ENV_ID)
    if curve:
        plots.append(plot_curves({config.experiment: curve}, run_dir / "curve.png"))
    title = f"ms_rcgrasp run: preset {config.preset}, experiment {config.experiment}"
    return write_report(run_dir, title, state.switches, state.evaluation, [*state.notes, provenance], plots,
                        before_whole=state.evaluation_before_whole, variant=variant_label(config.train.policy_variant))


def truncate_after(path: Path, keep: int | None) -> None:
    """Cut `path` back to its first `keep` bytes (what a checkpoint saw): the lines written after it
    belong to work that is redone, and would otherwise appear twice. None (a checkpoint older
    than this rule) leaves the file."""
    if keep is not None and path.exists() and path.stat().st_size > keep:
        os.truncate(path, keep)
