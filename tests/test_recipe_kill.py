"""A real SIGKILL of a tiny recipe run after its first checkpoint, then --resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))

import ddpg_filtered  # noqa: E402

TOTAL, CHECKPOINT, LOG_EVERY = 350, 175, 35  # the tiny preset's
OPTIONS = {"video_episodes": 0, "eval_episodes": 2, "progress": False}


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


def _kill_after_first_checkpoint(run: Path, cache: Path) -> list[int]:
    """Start the recipe in a process, SIGKILL it once it has logged past its first
    checkpoint; returns the e_p file's steps at the kill."""
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "ddpg_filtered.py"),
        "--preset",
        "tiny",
        "--run-dir",
        str(run),
        "--progress",
        "false",
    ]
    env = {**os.environ, "FIXRL_CACHE": str(cache), "OMP_NUM_THREADS": "1"}
    log = run.with_suffix(".log")
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    errors, deadline = run / "fixation_error.csv", time.time() + 400
    try:
        while time.time() < deadline and proc.poll() is None:
            manifest = run / "checkpoint" / "manifest.json"
            # two metric rows past the checkpoint: what a kill used to duplicate
            if (
                manifest.is_file()
                and errors.is_file()
                and len(errors.read_text().split()) > CHECKPOINT + 2 * LOG_EVERY
            ):
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.02)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL, log.read_text()[-3000:]
    return _steps(errors)


def test_sigkill_then_resume_logs_each_step_once_in_one_wandb_run(
    tmp_path, monkeypatch
):
    """SIGKILL after the first checkpoint, --resume: same final step, every CSV has
    each step once, one wandb id; then a corrupt latest checkpoint falls back to the
    previous one (a warning) and the run again ends with each step once."""
    cache, run = tmp_path / "cache", tmp_path / "run"
    monkeypatch.setenv("FIXRL_CACHE", str(cache))
    at_kill = _kill_after_first_checkpoint(run, cache)
    assert _step_of(run) == CHECKPOINT and max(at_kill) > CHECKPOINT + LOG_EVERY
    assert (run / "fig8_learning_curve.png").stat().st_size > 0

    cfg = {"preset": "tiny", "run_dir": str(run), "resume": True, **OPTIONS}
    config = ddpg_filtered.build_config(
        ddpg_filtered.Config, cfg, ddpg_filtered.PRESETS
    )
    table = ddpg_filtered.main(config)
    assert _step_of(run) == TOTAL and set(table) == {"train", "test"}
    _check_logs(run)
    run_id = (run / "wandb_run_id").read_text().strip()
    offline = sorted((run / "wandb").glob("offline-run-*"))
    assert len(offline) == 2 and all(d.name.endswith(f"-{run_id}") for d in offline)

    state = run / "checkpoint" / "state.pt"
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0xFF
    state.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match="previous checkpoint"):
        ddpg_filtered.main(config)
    assert _step_of(run) == TOTAL and (run / "checkpoint.corrupt").is_dir()
    _check_logs(run)
    assert len(list((run / "wandb").glob(f"offline-run-*-{run_id}"))) == 3
