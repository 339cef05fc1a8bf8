"""One migration of saved configs: every reader sees the options a run ran with."""

import dataclasses
import json
from pathlib import Path

import pytest

from fixrl.config.learner import LearnerConfig
from fixrl.config.migrate import BEFORE, CONFIG_VERSION, config_version, migrate
from fixrl.config.saved import (
    LEARNER_FIELDS,
    fingerprint,
    load_learner_config,
    save_learner_config,
)
from fixrl.experiments.ablation import run_action
from fixrl.training.run_folder import RunFolder


def _v1(**drop_and_set) -> dict:
    """A version-1 config.json: no config_version, as fixrl 0.1.0 wrote it."""
    values = json.loads(json.dumps(dataclasses.asdict(LearnerConfig())))
    for name, value in drop_and_set.items():
        if value is None:
            values.pop(name)
        else:
            values[name] = value
    return values


def test_a_saved_config_records_its_version_and_reads_back_equal(tmp_path):
    cfg = LearnerConfig(reward="noisy", seed=4, eval_sets=("test",))
    save_learner_config(cfg, tmp_path / "config.json")
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["config_version"] == CONFIG_VERSION
    assert load_learner_config(tmp_path / "config.json") == cfg


def test_a_missing_option_takes_the_value_its_run_used_not_todays_default(tmp_path):
    """A run from before detector_input / shared_trunk / conv_batch_norm's rename
    read gray images with two trunks and BatchNorm everywhere; every reader (the
    learner's loader, the run folder, the sweep) says so."""
    old = _v1(detector_input=None, detector_center=None, shared_trunk=None)
    old.pop("batch_norm")
    old["conv_batch_norm"] = True
    path = tmp_path / "config.json"
    path.write_text(json.dumps(old))
    cfg = load_learner_config(path)
    assert cfg.detector_input == "gray" != LearnerConfig().detector_input
    assert cfg.detector_center == "kde" != LearnerConfig().detector_center
    assert cfg.shared_trunk is False and cfg.batch_norm == "all"
    assert RunFolder(tmp_path).read_config() == json.loads(
        json.dumps(dataclasses.asdict(cfg))
    )
    # the sweep refuses to reuse the folder for today's default detector
    today = json.loads(json.dumps(dataclasses.asdict(LearnerConfig())))
    with pytest.raises(ValueError, match="detector_input: 'gray' -> 'rgb'"):
        run_action(tmp_path, today)


def test_conv_batch_norm_false_was_batch_norm_in_the_heads():
    values = _v1(batch_norm=None, conv_batch_norm=False)
    assert migrate(values, LEARNER_FIELDS)["batch_norm"] == "head"


def test_options_unknown_today_are_dropped_and_every_field_is_filled():
    out = migrate(_v1(n_step=None, retired_option=3), LEARNER_FIELDS)
    assert set(out) == LEARNER_FIELDS and out["n_step"] == BEFORE["n_step"]


def test_a_newer_config_or_one_that_is_not_a_learner_config_is_refused():
    with pytest.raises(ValueError, match="config_version 99, newer"):
        migrate({**_v1(), "config_version": 99}, LEARNER_FIELDS)
    with pytest.raises(ValueError, match="lacks gamma"):
        migrate(_v1(gamma=None), LEARNER_FIELDS)
    assert config_version(_v1()) == 1


def test_before_names_only_fields_of_todays_config():
    assert set(BEFORE) <= LEARNER_FIELDS


def test_an_option_added_later_keeps_fingerprints_while_it_has_its_old_value():
    """A config at the values runs had before n_step / trunk existed hashes as its
    release did; another value is hashed."""
    base = LearnerConfig()
    assert fingerprint(dataclasses.replace(base, n_step=BEFORE["n_step"])) == (
        fingerprint(base)
    )
    assert fingerprint(dataclasses.replace(base, n_step=3)) != fingerprint(base)


def test_every_committed_run_config_reads_with_todays_options():
    """The config.json of every run exported under docs/results/ (runs of several
    releases) reads as today's LearnerConfig: an option added since gets its value
    in ``BEFORE``, so that no run of an earlier release becomes unreadable."""
    root = Path(__file__).resolve().parents[1] / "docs" / "results"
    paths = sorted(root.rglob("config.json"))
    assert len(paths) > 10
    for path in paths:
        load_learner_config(path)
