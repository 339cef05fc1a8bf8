"""Check that a change leaves the learner's behaviour alone: the same tiny runs from
two checkouts give the same per-step e_p log, weights and evaluation table, and the
Table II report built from the committed run folders (``docs/results/table2/``) is
the same file for file.

Each case is a set of learner options on top of ``--preset tiny`` (the synchronous
collector: bitwise reproducible). Each checkout runs in its own process with its own
``fixrl`` first on ``PYTHONPATH``; both share one autoencoder cache.

    git worktree add /tmp/base <commit>
    python scripts/same_runs.py --base /tmp/base [--cache /tmp/fixrl_cache]
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import torch

from fixrl.cli import parse, usage_error

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "filtered (colour detector)": [],
    "supervised": ["--reward", "supervised"],
    "filtered (gray detector)": [
        "--detector-input", "gray", "--detector-center", "kde",
        "--detector-floor", "false",
    ],
    "noisy, exact detection, impulses, median": [
        "--reward", "noisy", "--detection", "exact", "--impulse-rate", "0.2",
        "--reward-median-window", "3",
    ],
}  # fmt: skip


def run(checkout: Path, options: list[str], run_dir: Path, cache: str) -> None:
    cmd = [sys.executable, str(checkout / "recipes" / "ddpg_filtered.py")]
    cmd += ["--preset", "tiny", "--run-dir", str(run_dir), "--progress", "false"]
    cmd += ["--wandb", "false", "--video-episodes", "0", *options]
    env = {**os.environ, "PYTHONPATH": str(checkout), "FIXRL_CACHE": cache}
    out = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(f"{cmd} failed:\n{out.stdout[-1500:]}{out.stderr[-1500:]}")


REPORT = [
    "--cases", "noisy", "filtered", "supervised", "paper", "--case-seeds", "paper=0",
    "--report-only", "--sweep-dir", "docs/results/table2",
]  # fmt: skip


def table2_report(checkout: Path, out: Path) -> dict[str, bytes]:
    """The Table II report of the committed runs, made by ``checkout``: file -> bytes.
    The sweep writes its config into the sweep folder, so it reads a copy."""
    sweep = out / "table2"
    shutil.copytree(checkout / "docs" / "results" / "table2", sweep)
    cmd = [sys.executable, str(checkout / "recipes" / "ablation_noise.py"), *REPORT]
    cmd[cmd.index("docs/results/table2")] = str(sweep)
    cmd += ["--report-dir", str(out / "report")]
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    done = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{cmd} failed:\n{done.stderr[-1500:]}")
    return {f.name: f.read_bytes() for f in sorted((out / "report").iterdir())}


def same(a: Path, b: Path) -> dict[str, bool]:
    # runs this script has just made itself, possibly with a checkout of fixrl 0.1.0,
    # whose states hold NumPy's RNG state as a pickled array
    wa = torch.load(a / "checkpoint" / "state.pt", weights_only=False)["agent"]["loss"]
    wb = torch.load(b / "checkpoint" / "state.pt", weights_only=False)["agent"]["loss"]
    table = "evaluation/table.json"
    return {
        "e_p log": (a / "fixation_error.csv").read_bytes()
        == (b / "fixation_error.csv").read_bytes(),
        "weights": wa.keys() == wb.keys()
        and all(torch.equal(wa[k], wb[k]) for k in wa),
        "table": json.loads((a / table).read_text())
        == json.loads((b / table).read_text()),
    }


@dataclass(frozen=True)
class Options:
    """The command line of ``scripts/same_runs.py``."""

    base: Path
    """The other checkout."""
    cache: str = ""
    """Autoencoder cache of both checkouts ('': $FIXRL_CACHE, else a temporary one)."""


def main() -> None:
    a = parse(Options, description=__doc__.splitlines()[0])
    if not (a.base / "recipes" / "ddpg_filtered.py").is_file():
        usage_error(Options, f"--base {a.base} is not a fixrl checkout")
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        cache = a.cache or os.environ.get("FIXRL_CACHE") or str(Path(tmp) / "cache")
        for i, (case, options) in enumerate(CASES.items()):
            runs = [Path(tmp) / f"{i}_{name}" for name in ("base", "here")]
            run(a.base, options, runs[0], cache)
            run(ROOT, options, runs[1], cache)
            result[case] = same(*runs)
        reports = [
            table2_report(c, Path(tmp) / n) for c, n in ((a.base, "b"), (ROOT, "h"))
        ]
        result["Table II report"] = {
            name: reports[0][name] == reports[1].get(name) for name in reports[0]
        }
    print(json.dumps(result))
    if not all(all(v.values()) for v in result.values()):
        raise SystemExit("the runs differ")


if __name__ == "__main__":
    main()
