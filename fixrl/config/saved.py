"""A learner config on disk and in a checkpoint: ``config.json`` written with its
``config_version``, read back from any release through ``migrate``, and the
fingerprint that says whether a checkpoint may resume under a config."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from fixrl.cli import build_config
from fixrl.config.learner import (
    EVAL_OPTIONS,
    RUNTIME_OPTIONS,
    LearnerConfig,
    resolved_values,
)
from fixrl.config.migrate import (
    ADDED_AFTER_FINGERPRINT,
    BEFORE,
    CONFIG_VERSION,
    migrate,
)

LEARNER_FIELDS = frozenset(f.name for f in dataclasses.fields(LearnerConfig))


def fingerprint(cfg: LearnerConfig) -> str:
    """Hash of the options that must not change across a resume (an option added
    after the hash's format is left out while it has the value runs had before it)."""
    volatile = RUNTIME_OPTIONS | EVAL_OPTIONS
    # tuples as lists; a None that stands for another option's value filled in
    values = resolved_values(json.loads(json.dumps(dataclasses.asdict(cfg))))
    stable = {
        k: v
        for k, v in values.items()
        if k not in volatile and not (k in ADDED_AFTER_FINGERPRINT and v == BEFORE[k])
    }
    return hashlib.sha256(json.dumps(stable, sort_keys=True).encode()).hexdigest()[:16]


def load_learner_config(path: str | Path) -> LearnerConfig:
    """The ``LearnerConfig`` of a saved ``config.json`` of any release (``migrate``)."""
    values = migrate(json.loads(Path(path).read_text()), LEARNER_FIELDS)
    return build_config(LearnerConfig, values)


def save_learner_config(cfg: LearnerConfig, path: Path) -> None:
    """Write ``config.json``: ``config_version`` and every option."""
    values = {"config_version": CONFIG_VERSION, **dataclasses.asdict(cfg)}
    path.write_text(json.dumps(values, indent=2, default=str) + "\n")
