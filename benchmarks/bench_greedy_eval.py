"""What the greedy evaluations during training cost: the recipe with and without them.

Runs ``recipes/ddpg_filtered.py`` for ``--steps`` steps with greedy evaluations
every ``--every`` steps (the learner's default 5000) and without them, alternating,
``--repeats`` times each, in subprocesses, and reads each run's training time from
its own log ("training done in ..."). ``cost`` = median training time with /
without - 1; the runs' own ``greedy_eval_s`` scalars give the time spent in the
evaluations. The supervised reward is the default here: it has the cheapest env
step, so the evaluations weigh the most (the evaluation env has no detector either
way). With 10,500 steps and a period of 5000 there are 3 evaluations (5000, 10,000
and the last step), one per 3500 steps against one per 4839 in a 150,000-step run:
the measured cost is an upper bound of a full run's.

    python benchmarks/bench_greedy_eval.py [--steps 10500] [--repeats 2] \
        [--out docs/results/bench_greedy_eval.json]
"""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fixrl.cli import parse
from fixrl.config.learner import RewardCase
from fixrl.options import PositiveInt
from fixrl.training.learning_curve import read_scalar_csv
from fixrl.training.run_folder import RunFolder

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_greedy_eval.py``."""

    steps: PositiveInt = 10_500
    """Training steps of each run."""
    every: PositiveInt = 5000
    """Steps between greedy evaluations of the runs with them."""
    reward: RewardCase = "supervised"
    """The learner's reward case."""
    repeats: PositiveInt = 2
    """Runs with and without greedy evaluations, alternating (medians)."""
    out: str = "docs/results/bench_greedy_eval.json"
    """The JSON result."""


def train_seconds(log: str) -> float:
    found = re.search(r"training done in (\d+) s", log)
    if not found:
        raise RuntimeError(f"no training time in the run's output:\n{log[-2000:]}")
    return float(found.group(1))


def run(steps: int, every: int, reward: str, folder: Path) -> dict:
    cmd = [sys.executable, str(ROOT / "recipes" / "ddpg_filtered.py")]
    cmd += ["--total-steps", str(steps), "--reward", reward, "--run-dir", str(folder)]
    cmd += ["--greedy-eval-every", str(every), "--eval-episodes", "1"]
    cmd += ["--video-episodes", "0", "--progress", "false", "--wandb", "false"]
    cmd += ["--checkpoint-every", str(steps)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
    if out.returncode:
        raise RuntimeError(out.stdout[-2000:] + out.stderr[-2000:])
    evals = read_scalar_csv(RunFolder(folder).scalar("greedy_eval_s"))[1].tolist()
    return {
        "train_s": train_seconds(out.stdout),
        "greedy_s": sum(evals),
        "evals": len(evals),
    }


def main() -> None:
    a = parse(Options, description=__doc__.splitlines()[0])
    runs: dict[str, list[dict]] = {"with": [], "without": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeats):
            order = ("with", "without") if i % 2 == 0 else ("without", "with")
            for mode in order:
                every = a.every if mode == "with" else 0
                folder = Path(tmp) / f"{mode}_{i}"
                runs[mode].append(run(a.steps, every, a.reward, folder))
    med = {m: float(np.median([r["train_s"] for r in v])) for m, v in runs.items()}
    result = {
        "steps": a.steps,
        "greedy_eval_every": a.every,
        "reward": a.reward,
        "repeats": a.repeats,
        "median_train_s": med,
        "cost": med["with"] / med["without"] - 1,
        "greedy_s_per_eval": float(
            np.median([r["greedy_s"] / r["evals"] for r in runs["with"]])
        ),
        "runs": runs,
        "cores": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=2) + "\n")
    print(
        json.dumps(
            {k: result[k] for k in ("cost", "median_train_s", "greedy_s_per_eval")}
        )
    )


if __name__ == "__main__":
    main()
