"""A real SIGKILL of a tiny recipe run after its first checkpoint, then --resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOTAL, CHECKPOINT, LOG_EVERY = 350, 175, 35  # the tiny preset's
OPTIONS = ("--video-episodes", "0", "--eval-episodes", "2")


def _steps(path: Path) -> list[int]:
    return [int(r.split(",")[0]) for r in path.read_text().split() if r[0].isdigit()]


def _step_of(run: Path) -> int:
    return json.loads((run / "checkpoint" / "manifest.json").read_text())["step"]


def _check_logs(run: Path) -> None:
    """Every CSV of the run holds each step once; the e_p file every step."""
    assert _steps(run / "fixation_error.csv") == list(range(1, TOTAL + 1))
    scalars = sorted((run / "metrics").rglob("*.csv"))
    assert len(scalars) >= 5
    for path in scalars:
        steps = _steps(path)
        assert steps == sorted(set(steps)), f"{path.name}: a step twice or disordered"
        assert all(s % LOG_EVERY == 0 for s in steps), path.name
    full = _steps(run / "metrics" / "scalars" / "fixation_error_px.csv")
    assert full == list(range(LOG_EVERY, TOTAL + 1, LOG_EVERY))


def _recipe(run: Path, cache: Path, *extra: str, kill_past: int | None = None) -> str:
    """Run the recipe in its own process, as a user does; with ``kill_past``, SIGKILL
    it once a checkpoint exists and the e_p file is past that step. Returns its
    output."""
    cmd = [sys.executable, str(ROOT / "recipes" / "ddpg_filtered.py"), "--preset"]
    cmd += ["tiny", "--run-dir", str(run), "--progress", "false", *extra]
    # not the test process's wandb service (WANDB_SERVICE, set once an earlier test
    # logged to wandb in-process): sharing it, the killed run's id stayed "in use"
    env = {k: v for k, v in os.environ.items() if k != "WANDB_SERVICE"}
    env.update(FIXRL_CACHE=str(cache), OMP_NUM_THREADS="1")
    log = run.with_suffix(f".{len(list(run.parent.glob('*.log')))}.log")
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    errors, deadline = run / "fixation_error.csv", time.time() + 600
    try:
        while kill_past is not None and proc.poll() is None:
            manifest = run / "checkpoint" / "manifest.json"
            if manifest.is_file() and max(_steps(errors), default=0) > kill_past:
                os.kill(proc.pid, signal.SIGKILL)
                break
            assert time.time() < deadline, "the run took too long to reach the kill"
            time.sleep(0.02)
        proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    expected = -signal.SIGKILL if kill_past is not None else 0
    assert proc.returncode == expected, log.read_text()[-3000:]
    return log.read_text()


def test_sigkill_then_resume_logs_each_step_once_in_one_wandb_run(tmp_path):
    """SIGKILL after the first checkpoint, --resume: same final step, every CSV has
    each step once, one wandb id; then a corrupt latest checkpoint falls back to the
    previous one (a warning) and the run again ends with each step once."""
    cache, run = tmp_path / "cache", tmp_path / "run"
    # two metric rows past the checkpoint: what a kill used to leave duplicated
    _recipe(run, cache, kill_past=CHECKPOINT + 2 * LOG_EVERY)
    assert _step_of(run) == CHECKPOINT
    assert max(_steps(run / "fixation_error.csv")) > CHECKPOINT + 2 * LOG_EVERY
    assert (run / "fig8_learning_curve.png").stat().st_size > 0

    _recipe(run, cache, "--resume", *OPTIONS)
    assert _step_of(run) == TOTAL
    _check_logs(run)
    run_id = (run / "wandb_run_id").read_text().strip()
    offline = sorted((run / "wandb").glob("offline-run-*"))
    assert len(offline) == 2 and all(d.name.endswith(f"-{run_id}") for d in offline)

    state = run / "checkpoint" / "state.pt"
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0xFF
    state.write_bytes(bytes(data))
    out = _recipe(run, cache, "--resume", *OPTIONS)
    assert "resuming from the previous checkpoint" in out
    assert f"resumed {run} at step {CHECKPOINT}" in out
    assert _step_of(run) == TOTAL and (run / "checkpoint.corrupt").is_dir()
    _check_logs(run)
    assert len(list((run / "wandb").glob(f"offline-run-*-{run_id}"))) == 3
