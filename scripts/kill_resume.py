"""SIGKILL a recipe run at random steps, resume it each time, check its logs.

    python scripts/kill_resume.py                 # tiny preset, 3 kills, seed 0
    python scripts/kill_resume.py --kills 5 --seed 1 --run-dir runs/kill_resume

Each kill comes when the per-step e_p file reaches a step drawn uniformly from the
steps left (so a kill may land before a checkpoint, between two, or while one is
being written); the run is then resumed with ``--resume``, and killed again, until a
last resume finishes it. Checked at the end: every CSV of the run holds each step at
most once and the e_p file every step once, one wandb run id across all the
processes, and the final checkpoint's step. Prints one JSON line (and writes it with
``--out``).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fixrl.cli import parse
from fixrl.options import NonNegativeInt, PositiveInt

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Options:
    """The command line of ``scripts/kill_resume.py``."""

    kills: NonNegativeInt = 3
    """SIGKILLs before the last resume."""
    seed: NonNegativeInt = 0
    """Seed of the kill steps."""
    total_steps: PositiveInt = 700
    """The run's training steps."""
    run_dir: str = "runs/kill_resume"
    """The run folder (deleted first)."""
    out: str = ""
    """Also write the JSON line to this file ('': none)."""


def rows(path: Path) -> list[int]:
    if not path.is_file():
        return []
    return [int(r.split(",")[0]) for r in path.read_text().split() if r[0].isdigit()]


def run_until(cmd: list[str], run: Path, kill_at: int | None, log: Path) -> int:
    """Run ``cmd``; SIGKILL it once the e_p file reaches step ``kill_at`` (None: let
    it finish). Returns the last logged step when it stopped."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with open(log, "a") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    errors = run / "fixation_error.csv"
    while proc.poll() is None:
        if kill_at is not None and errors.is_file():
            steps = rows(errors)
            if steps and steps[-1] >= kill_at:
                os.kill(proc.pid, signal.SIGKILL)
                break
        time.sleep(0.02)
    proc.wait()
    if kill_at is None and proc.returncode != 0:
        raise RuntimeError(f"the last resume failed, see {log}")
    return max(rows(errors), default=0)


def check(run: Path, total: int) -> dict:
    """Duplicates per CSV, missing e_p steps, wandb ids, final step."""
    csvs = [run / "fixation_error.csv", *sorted((run / "metrics").rglob("*.csv"))]
    duplicates = {p.name: len(rows(p)) - len(set(rows(p))) for p in csvs}
    missing = sorted(set(range(1, total + 1)) - set(rows(run / "fixation_error.csv")))
    ids = {d.name.rsplit("-", 1)[-1] for d in (run / "wandb").glob("offline-run-*")}
    manifest = json.loads((run / "checkpoint" / "manifest.json").read_text())
    return {
        "csv_files": len(csvs),
        "duplicate_rows": sum(duplicates.values()),
        "missing_steps": len(missing),
        "wandb_run_ids": sorted(ids),
        "wandb_processes": len(list((run / "wandb").glob("offline-run-*"))),
        "final_step": manifest["step"],
    }


def main(argv: list[str] | None = None) -> dict:
    args = parse(Options, argv, description=__doc__)
    run = Path(args.run_dir)
    shutil.rmtree(run, ignore_errors=True)
    run.parent.mkdir(parents=True, exist_ok=True)
    log = run.with_suffix(".log")
    log.unlink(missing_ok=True)
    base = [
        sys.executable,
        str(ROOT / "recipes" / "ddpg_filtered.py"),
        "--preset",
        "tiny",
        "--run-dir",
        str(run),
        "--progress",
        "false",
        "--total-steps",
        str(args.total_steps),
        "--video-episodes",
        "0",
        "--eval-episodes",
        "2",
    ]
    rng = np.random.default_rng(args.seed)
    kills, reached, start = [], 0, time.time()
    for i in range(args.kills):
        kill_at = int(rng.integers(reached + 1, args.total_steps))
        cmd = base + (["--resume"] if i else [])
        reached = run_until(cmd, run, kill_at, log)
        kills.append({"drawn": kill_at, "logged_at_kill": reached})
    run_until(base + ["--resume"], run, None, log)
    report = {
        "total_steps": args.total_steps,
        "kills": kills,
        **check(run, args.total_steps),
        "seconds": round(time.time() - start, 1),
    }
    line = json.dumps(report)
    print(line)
    if args.out:
        Path(args.out).write_text(line + "\n")
    return report


if __name__ == "__main__":
    main()
