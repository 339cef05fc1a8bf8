"""The run folder ``runs/<name>/``: every path a run writes, and what "finished" means.

The learner writes, the sweep plans, the reports read and ``export_run`` copies one
layout; its names live here and nowhere else:

    config.json             the LearnerConfig
    provenance.json         commit, versions, command, cores: one entry per start
    fixation_error.csv      e_p at every training step (gzipped in docs/results/)
    metrics/scalars/*.csv   TorchRL's CSV logger, one file per scalar
    wandb/, wandb_run_id    offline wandb, the same id on every resume
    checkpoint/(.prev)      the latest (and previous) checkpoint
    fig8_learning_curve.png this run's Fig. 8
    evaluation/             Algorithm 2: errors_<set>.csv, table.json, table.md,
                            per_object.json, cdf.png, evaluation.gif
    train.log               a sweep's log of the run
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from fixrl.config.migrate import migrate
from fixrl.config.saved import LEARNER_FIELDS

CONFIG = "config.json"
PROVENANCE = "provenance.json"
ERRORS_CSV = "fixation_error.csv"
METRICS_DIR = "metrics"
WANDB_ID_FILE = "wandb_run_id"
CHECKPOINT = "checkpoint"
MANIFEST = "manifest.json"
EVALUATION = "evaluation"
TABLE = "table.json"
PER_OBJECT = "per_object.json"
LEARNING_CURVE_PNG = "fig8_learning_curve.png"
TRAIN_LOG = "train.log"
REPORT_SETS = ("train", "test")
"""The object sets whose evaluation a finished run has (Table II's two columns)."""


def errors_file(object_set: str) -> str:
    """The name of a set's per-episode errors in ``evaluation/``."""
    return f"errors_{object_set}.csv"


@dataclass(frozen=True)
class RunFolder:
    """The paths of one run folder, and its readers."""

    path: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def config(self) -> Path:
        return self.path / CONFIG

    @property
    def checkpoint(self) -> Path:
        return self.path / CHECKPOINT

    @property
    def evaluation(self) -> Path:
        return self.path / EVALUATION

    @property
    def scalars(self) -> Path:
        return self.path / METRICS_DIR / "scalars"

    def scalar(self, name: str) -> Path:
        """The CSV of a logged scalar (``step,value`` rows, no header)."""
        return self.scalars / f"{name}.csv"

    def errors(self, object_set: str) -> Path:
        """Algorithm 2's per-episode e_p on ``object_set``."""
        return self.evaluation / errors_file(object_set)

    @property
    def per_object(self) -> Path:
        return self.evaluation / PER_OBJECT

    @property
    def curve(self) -> Path:
        """The per-step e_p file: ``fixation_error.csv``, or the gzip copy kept in
        ``docs/results/`` (NumPy reads either)."""
        plain = self.path / ERRORS_CSV
        packed = plain.with_name(plain.name + ".gz")
        return packed if packed.exists() and not plain.exists() else plain

    def has_checkpoint(self) -> bool:
        """A complete checkpoint (its manifest is written last) is there."""
        return (self.checkpoint / MANIFEST).is_file()

    def finished(self) -> bool:
        """Trained and evaluated: the per-step e_p log, and Algorithm 2's table and
        errors on the training and test sets. The one definition the sweep, the
        reports and the export use."""
        evaluated = (self.evaluation / TABLE).exists() and all(
            self.errors(s).exists() for s in REPORT_SETS
        )
        return evaluated and self.curve.exists()

    def read_config(self) -> dict:
        """The run's options, migrated to today's fields: a run saved by an older
        release reads with the values it ran with (``fixrl.config.migrate``)."""
        return migrate(json.loads(self.config.read_text()), LEARNER_FIELDS)
