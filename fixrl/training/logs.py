"""Run logs: offline wandb + TorchRL CSV scalars, and the per-step e_p file (Fig. 8)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
from torchrl.record.loggers import CSVLogger, WandbLogger


class Logs:
    """Offline wandb + TorchRL CSV scalars, and the per-step e_p file (Fig. 8 data)."""

    def __init__(self, run_dir: Path, *, wandb: bool = True):
        self.loggers = [CSVLogger(exp_name="metrics", log_dir=str(run_dir))]
        if wandb:
            os.environ.setdefault("WANDB_SILENT", "true")  # offline: nothing to report
            self.loggers.append(
                WandbLogger(
                    exp_name=run_dir.name,
                    offline=True,
                    save_dir=str(run_dir),
                    project="fixrl",
                )
            )
        self._ep_file = open(run_dir / "fixation_error.csv", "a", newline="")
        self._ep_csv = csv.writer(self._ep_file)
        if self._ep_file.tell() == 0:
            self._ep_csv.writerow(["step", "fixation_error_px"])

    def truncate(self, step: int) -> None:
        """Forget the e_p rows after ``step``: a killed run re-does them on resume."""
        self._ep_file.close()
        path = Path(self._ep_file.name)
        rows = path.read_text().splitlines()
        kept = [rows[0]] + [r for r in rows[1:] if int(r.split(",")[0]) <= step]
        path.write_text("\n".join(kept) + "\n")
        self._ep_file = open(path, "a", newline="")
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

    def close(self) -> None:
        self._ep_file.close()
        for logger in self.loggers:
            if isinstance(logger, WandbLogger):
                logger.experiment.finish()
