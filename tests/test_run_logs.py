"""Logs and checkpoints that survive a kill: CSVs, wandb id, Fig. 8, fallback."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from fixrl.training.checkpoint import (
    CheckpointError,
    CheckpointMismatch,
    load_checkpoint,
    previous_path,
    resume_checkpoint,
    save_checkpoint,
)
from fixrl.training.learning_curve import episode_final_errors
from fixrl.training.logs import Logs, truncate_csv, wandb_run_id


def test_truncate_csv_keeps_header_and_rows_up_to_the_step(tmp_path):
    """Rows after the step and a row cut without its newline go; the header stays."""
    path = tmp_path / "x.csv"
    path.write_text("step,value\n1,0.5\n5,0.1\n10,0.2\n15,0.3\n2")
    assert truncate_csv(path, 10) == 2
    assert path.read_text() == "step,value\n1,0.5\n5,0.1\n10,0.2\n"
    headless = tmp_path / "scalar.csv"
    headless.write_text("35,1.0\n70,2.0\n")
    assert truncate_csv(headless, 35) == 1 and headless.read_text() == "35,1.0\n"


def test_logs_truncate_every_csv_of_the_run(tmp_path):
    """Logs.truncate cuts the e_p file and every metrics/scalars CSV to the step."""
    logs = Logs(tmp_path, wandb=False)
    logs.fixation_errors(1, [float(t) for t in range(1, 11)])
    for step in (5, 10):
        logs.scalars({"reward": 0.1 * step, "loss_value": 1.0}, step)
    logs.close()
    logs = Logs(tmp_path, wandb=False)
    logs.truncate(5)
    logs.fixation_errors(6, [6.0])
    logs.scalars({"reward": 0.6}, 6)
    logs.close()
    files = logs.csv_files()
    assert len(files) == 3  # the e_p file, reward.csv, loss_value.csv
    steps = {f.name: [r.split(",")[0] for r in f.read_text().split()] for f in files}
    assert steps["fixation_error.csv"] == ["step", "1", "2", "3", "4", "5", "6"]
    assert steps["reward.csv"] == ["5", "6"] and steps["loss_value.csv"] == ["5"]


def test_wandb_run_id_is_kept_in_the_run_folder(tmp_path):
    """The first call makes an 8-character id; later calls (a resume) read it back."""
    first = wandb_run_id(tmp_path)
    assert len(first) == 8 and first.isalnum()
    assert wandb_run_id(tmp_path) == first
    other = tmp_path / "other"
    other.mkdir()
    assert wandb_run_id(other) != first


def test_learning_curve_reads_the_episodes_last_steps(tmp_path):
    """Fig. 8's points are the e_p at steps k * episode_steps; the PNG is written."""
    logs = Logs(tmp_path, wandb=False)
    logs.fixation_errors(1, [100.0 - t for t in range(1, 22)])  # 3 episodes of 7
    png = logs.learning_curve(7)
    logs.close()
    steps, errors = episode_final_errors(tmp_path / "fixation_error.csv", 7)
    assert steps.tolist() == [7, 14, 21] and errors.tolist() == [93.0, 86.0, 79.0]
    assert png.stat().st_size > 1000


def _buffer(n: int) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(16), batch_size=2)
    if n:
        rb.extend(TensorDict({"x": torch.arange(n, dtype=torch.float32)}, [n]))
    return rb


def test_save_keeps_the_previous_checkpoint(tmp_path):
    """After two saves the latest and the previous checkpoint both load."""
    ckpt = tmp_path / "checkpoint"
    for step in (1, 2):
        save_checkpoint(ckpt, {"step": step}, _buffer(step), "fp", step)
    assert load_checkpoint(ckpt, None, "fp")["step"] == 2
    assert load_checkpoint(previous_path(ckpt), None, "fp")["step"] == 1
    assert "files" in json.loads((ckpt / "manifest.json").read_text())
    assert not ckpt.with_name("checkpoint.tmp").exists()


def test_a_full_disk_stops_the_checkpoint_clearly(tmp_path, monkeypatch):
    """A disk without room for another checkpoint of the last one's size is refused
    before anything is written; a disk that fills up while writing (ENOSPC) removes
    the partial folder. Both name the space and --resume; the latest checkpoint
    stays loadable."""
    import errno
    import shutil
    from collections import namedtuple

    from fixrl.training import checkpoint

    ckpt = tmp_path / "checkpoint"
    save_checkpoint(ckpt, {"step": 1}, _buffer(1), "fp", 1)
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _: usage(10, 10, 0))
    with pytest.raises(CheckpointError, match="not enough disk space.*--resume"):
        save_checkpoint(ckpt, {"step": 2}, _buffer(2), "fp", 2)
    assert not ckpt.with_name("checkpoint.tmp").exists()
    monkeypatch.undo()

    def full(*args, **kwargs):
        (tmp_path / "checkpoint.tmp" / "partial").write_bytes(b"x" * 1000)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint.torch, "save", full)
    with pytest.raises(CheckpointError, match="disk filled up.*step 2.*--resume"):
        save_checkpoint(ckpt, {"step": 2}, _buffer(2), "fp", 2)
    assert not ckpt.with_name("checkpoint.tmp").exists()
    monkeypatch.undo()
    assert load_checkpoint(ckpt, None, "fp")["step"] == 1


def test_a_deleted_buffer_leaves_the_state_loadable(tmp_path):
    """A finished run's replay buffer deleted to free disk: its state (what an
    evaluation or a study reads) still loads and is still checked; resuming
    training from it, which needs the buffer, is refused."""
    import shutil

    ckpt = tmp_path / "checkpoint"
    save_checkpoint(ckpt, {"step": 3}, _buffer(3), "fp", 3)
    shutil.rmtree(ckpt / "buffer")
    assert load_checkpoint(ckpt, None, "fp")["step"] == 3
    with pytest.raises(CheckpointError, match="missing or changed.*buffer/"):
        load_checkpoint(ckpt, _buffer(0), "fp")
    (ckpt / "state.pt").write_bytes(b"damaged")
    with pytest.raises(CheckpointError, match="corrupt.*state.pt"):
        load_checkpoint(ckpt, None, "fp")


def test_corrupt_latest_checkpoint_falls_back_to_the_previous(tmp_path):
    """A latest state.pt with flipped bytes fails its checksum: resume warns, loads the
    previous checkpoint (buffer too), and sets the corrupt one aside."""
    ckpt = tmp_path / "checkpoint"
    for step in (1, 2):
        save_checkpoint(ckpt, {"step": step}, _buffer(step + 2), "fp", step)
    data = bytearray((ckpt / "state.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (ckpt / "state.pt").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(ckpt, None, "fp")
    buffer = _buffer(0)
    with pytest.warns(UserWarning, match="previous checkpoint"):
        state = resume_checkpoint(ckpt, buffer, "fp")
    assert state["step"] == 1 and len(buffer) == 3
    assert load_checkpoint(ckpt, None, "fp")["step"] == 1  # promoted to the latest
    assert ckpt.with_name("checkpoint.corrupt").is_dir()


def test_missing_latest_falls_back_and_mismatch_does_not(tmp_path):
    """A kill between the two renames (no latest) resumes from the previous one; a
    checkpoint of another configuration is refused, not skipped."""
    ckpt = tmp_path / "checkpoint"
    for step in (1, 2):
        save_checkpoint(ckpt, {"step": step}, _buffer(1), "fp", step)
    with pytest.raises(CheckpointMismatch, match="another configuration"):
        resume_checkpoint(ckpt, None, "other")
    ckpt.rename(tmp_path / "lost")
    with pytest.warns(UserWarning, match="previous checkpoint"):
        assert resume_checkpoint(ckpt, None, "fp")["step"] == 1
    assert resume_checkpoint(tmp_path / "none", None, "fp") is None


def test_steps_until_the_greedy_curve_stays_below():
    """The first logged step from which no later value is above the threshold."""
    from fixrl.evaluation.greedy_curve import steps_until_stays_below

    steps = np.array([1000, 2000, 3000, 4000, 5000])
    assert steps_until_stays_below(steps, np.array([9, 4, 6, 5, 3]), 5.0) == 4000
    assert steps_until_stays_below(steps, np.array([4, 4, 4, 4, 4]), 5.0) == 1000
    assert steps_until_stays_below(steps, np.array([4, 4, 4, 4, 6]), 5.0) is None
    assert steps_until_stays_below(steps[:0], np.array([]), 5.0) is None


def test_run_folder_says_when_a_run_is_finished(tmp_path):
    """One definition of "finished": the per-step e_p log (plain or gzipped) and
    Algorithm 2's table and errors on both sets; a missing piece says no."""
    from fixrl.training.run_folder import RunFolder

    run = RunFolder(tmp_path / "run")
    run.evaluation.mkdir(parents=True)
    for name in ("table.json", "errors_train.csv", "errors_test.csv"):
        (run.evaluation / name).write_text("x\n")
    assert not run.finished()  # no per-step log yet
    (run.path / "fixation_error.csv.gz").write_bytes(b"")
    assert run.finished() and run.curve.name == "fixation_error.csv.gz"
    (run.path / "fixation_error.csv").write_text("step,fixation_error_px\n")
    assert run.curve.name == "fixation_error.csv"  # the live file wins
    run.errors("test").unlink()
    assert not run.finished() and not run.has_checkpoint()
