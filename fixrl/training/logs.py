"""Run logs: offline wandb + TorchRL CSV scalars, and the per-step e_p file (Fig. 8).

A run killed after a checkpoint and resumed keeps one row per step: ``Logs.truncate``
cuts every CSV of the run back to the checkpoint's step, and wandb continues the same
run (its id is kept in the run folder, ``WANDB_ID_FILE``).
"""

from __future__ import annotations

import csv
import os
import uuid
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.record.loggers import CSVLogger, WandbLogger

from fixrl import keys
from fixrl.constants import DETECTION_IMPULSE_PX, FULL_IMAGE_SIZE, NEAR_FIXATION_PX
from fixrl.training.learning_curve import plot_learning_curve
from fixrl.training.run_folder import (
    ERRORS_CSV,
    LEARNING_CURVE_PNG,
    METRICS_DIR,
    WANDB_ID_FILE,
    RunFolder,
)

GREEDY_KEY = "greedy_fixation_error_px"  # mean greedy e_p during training
DETECTION_VIEWS = (
    (keys.DETECTION_LEFT, keys.PROJECTION_LEFT, keys.IN_VIEW_LEFT),
    (keys.DETECTION_RIGHT, keys.PROJECTION_RIGHT, keys.IN_VIEW_RIGHT),
)


def detection_errors(
    nxt: TensorDictBase, camera: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Camera ``camera``'s detection against the truth over the flat batch: its error
    (px), whether its object is in view, and whether it is near fixation (in view,
    its projection within ``NEAR_FIXATION_PX`` of the centre); (N,) each. Detections
    and projections are in the 200 x 200 frame whatever the render size."""
    detection_key, projection_key, in_view_key = DETECTION_VIEWS[camera]
    projection = nxt.get(projection_key).reshape(-1, 2).float()
    error = (nxt.get(detection_key).reshape(-1, 2) - projection).norm(dim=-1)
    seen = nxt.get(in_view_key).reshape(-1).bool()
    centre = FULL_IMAGE_SIZE / 2.0
    near = seen & ((projection - centre).norm(dim=-1) <= NEAR_FIXATION_PX)
    return error, seen, near


def near_fixation_detection(nxt: TensorDictBase) -> dict[str, float]:
    """The detector against the truth: where a camera is near fixation (its object's
    projection within ``NEAR_FIXATION_PX`` of the centre), the median error (px) and
    the rate of impulses (errors > ``DETECTION_IMPULSE_PX``) over the batch's frames
    and both cameras (``detection_near_px``, ``detection_near_impulses``); and the
    same over every frame whose object is in view (``detection_px``,
    ``detection_impulses``: a policy that lost fixation has no near frames). Empty
    without detections."""
    if keys.DETECTION_LEFT not in nxt.keys():
        return {}
    near_errors, seen_errors = [], []
    for camera in range(len(DETECTION_VIEWS)):
        error, seen, near = detection_errors(nxt, camera)
        near_errors.append(error[near])
        seen_errors.append(error[seen])
    out = {}
    for name, errors in (("detection_near", near_errors), ("detection", seen_errors)):
        error = torch.cat(errors)
        if error.numel():
            out[f"{name}_px"] = float(error.median())
            impulses = (error > DETECTION_IMPULSE_PX).float().mean()
            out[f"{name}_impulses"] = float(impulses)
    return out


def truncate_csv(path: Path, step: int) -> int:
    """Keep a CSV's header and its rows of steps <= ``step``; returns rows dropped.

    The first column is the step. A row without its newline (cut by a kill in the
    middle of a write) or whose step does not parse is dropped too.
    """
    path = Path(path)
    lines = path.read_text().splitlines(keepends=True)
    kept, dropped = [], 0
    for i, line in enumerate(lines):
        first, complete = line.split(",", 1)[0].strip(), line.endswith("\n")
        if complete and i == 0 and not first.isdigit():
            kept.append(line)  # the header
        elif complete and first.isdigit() and int(first) <= step:
            kept.append(line)
        else:
            dropped += 1
    if dropped:
        path.write_text("".join(kept))
    return dropped


def wandb_run_id(run_dir: Path) -> str:
    """The run's wandb id, created on the first call and kept in the run folder."""
    path = Path(run_dir) / WANDB_ID_FILE
    if path.is_file() and path.read_text().strip():
        return path.read_text().strip()
    run_id = uuid.uuid4().hex[:8]  # wandb's own ids are 8 characters of [a-z0-9]
    path.write_text(run_id + "\n")
    return run_id


class Logs:
    """Offline wandb + TorchRL CSV scalars, and the per-step e_p file (Fig. 8 data)."""

    def __init__(self, run_dir: Path, *, wandb: bool = True):
        self.run_dir = Path(run_dir)
        self.loggers = [CSVLogger(exp_name=METRICS_DIR, log_dir=str(run_dir))]
        if wandb:
            os.environ.setdefault("WANDB_SILENT", "true")  # offline: nothing to report
            self.loggers.append(
                WandbLogger(
                    exp_name=self.run_dir.name,
                    offline=True,
                    save_dir=str(run_dir),
                    project="fixrl",
                    # the same id on every resume: one wandb run (resume="allow")
                    id=wandb_run_id(self.run_dir),
                )
            )
        self._ep_file = open(self.run_dir / ERRORS_CSV, "a", newline="")
        self._ep_csv = csv.writer(self._ep_file)
        if self._ep_file.tell() == 0:
            self._ep_csv.writerow(["step", "fixation_error_px"])
            self._ep_file.flush()

    def csv_files(self) -> list[Path]:
        """Every step-indexed CSV of the run: the e_p file and the metric scalars."""
        return [
            self.run_dir / ERRORS_CSV,
            *sorted((self.run_dir / METRICS_DIR).rglob("*.csv")),
        ]

    def truncate(self, step: int) -> None:
        """Forget every CSV row after ``step``: a killed run re-does them on resume.

        Call before the first new row: the CSVLogger opens its files on first use.
        """
        self._ep_file.close()
        for path in self.csv_files():
            truncate_csv(path, step)
        self._ep_file = open(self.run_dir / ERRORS_CSV, "a", newline="")
        self._ep_csv = csv.writer(self._ep_file)

    def fixation_errors(self, first_step: int, errors: np.ndarray) -> None:
        self._ep_csv.writerows(
            (first_step + i, f"{e:.3f}") for i, e in enumerate(errors)
        )
        self._ep_file.flush()

    def scalars(self, metrics: dict[str, float], step: int) -> None:
        for logger in self.loggers:
            for name, value in metrics.items():
                logger.log_scalar(name, value, step=step)

    def learning_curve(self, episode_steps: int, title: str = "") -> Path:
        """Fig. 8 of this run so far, as ``fig8_learning_curve.png`` in the run."""
        self._ep_file.flush()
        out = self.run_dir / LEARNING_CURVE_PNG
        greedy = RunFolder(self.run_dir).scalar(GREEDY_KEY)
        plot_learning_curve(
            self.run_dir / ERRORS_CSV, episode_steps, out, title, greedy_csv=greedy
        )
        return out

    def close(self) -> None:
        self._ep_file.close()
        for logger in self.loggers:
            if isinstance(logger, WandbLogger):
                logger.experiment.finish()
