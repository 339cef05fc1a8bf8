"""Every option of the sweep and of the pretraining is checked before work starts,
as the learner's are (tests/test_learner_options.py); the checker's own rules."""

import dataclasses
from typing import Annotated

import pytest
from conftest import load_recipe

from fixrl.experiments import ablation
from fixrl.models.autoencoder import AutoencoderConfig
from fixrl.options import NON_EMPTY, PositiveInt, Range, check_value
from fixrl.pretrain.data import GridSpec
from fixrl.pretrain.train import PretrainConfig

ablation_noise = load_recipe("ablation_noise")

SWEEP_BAD = {
    "cases": (),
    "seeds": (),
    "case_seeds": ("paper",),
    "sweep_dir": 3,
    "report_dir": None,
    "learner_preset": "huge",
    "total_steps": -1,
    "eval_episodes": -1,
    "learner_args": 5,
    "threads": 0,
    "workers": 0,
    "ray_address": 1,
    "report_only": "yes",
    "export_dir": 2,
    "smoothing": 0.0,
    "reach_px": -10.0,
    "oracle_placements": -1,
}

PRETRAIN_BAD = {
    "epochs": 0,
    "batch_size": 0,
    "lr": 0.0,
    "warmup_steps": -1,
    "val_fraction": 1.0,
    "seed": -1,
    "occluders": 1.5,
    "occluder_size": 0.01,
    "threads": 0,
    "cache": 5,
    "progress": "no",
    "if_missing": "maybe",
}
NESTED_BAD = {
    "grid": lambda: GridSpec(n_pan=0),
    "model": lambda: AutoencoderConfig(hidden=0),
}


def test_the_tables_cover_every_option():
    """A new option of either config cannot be added without a bad value here."""
    sweep = {f.name for f in dataclasses.fields(ablation.AblationConfig)}
    pretrain = {f.name for f in dataclasses.fields(PretrainConfig)}
    assert set(SWEEP_BAD) == sweep
    assert set(PRETRAIN_BAD) | set(NESTED_BAD) == pretrain


@pytest.mark.parametrize("name", sorted(SWEEP_BAD))
def test_every_sweep_option_refuses_a_bad_value(name, tmp_path):
    """The sweep refuses the value before it plans or runs anything."""
    cfg = ablation.AblationConfig(sweep_dir=str(tmp_path / "sweep"))
    cfg = dataclasses.replace(cfg, **{name: SWEEP_BAD[name]})
    with pytest.raises(ValueError, match=name.split("_")[0]):
        ablation_noise.main(cfg)
    assert not (tmp_path / "sweep").exists()


@pytest.mark.parametrize("name", sorted(PRETRAIN_BAD))
def test_every_pretraining_option_refuses_a_bad_value(name):
    """PretrainConfig refuses the value when it is made, naming the option."""
    with pytest.raises(ValueError, match=name):
        PretrainConfig(**{name: PRETRAIN_BAD[name]})


@pytest.mark.parametrize("name", sorted(NESTED_BAD))
def test_the_nested_pretraining_configs_check_themselves(name):
    with pytest.raises(ValueError, match="must be"):
        NESTED_BAD[name]()


def test_the_pretraining_command_line_refuses_at_parse_time(capsys):
    from fixrl.pretrain.__main__ import parse_args

    with pytest.raises(SystemExit) as exit_:
        parse_args(["--lr", "-1"])
    assert exit_.value.code == 2
    assert "--lr" in capsys.readouterr().err


def test_check_value_rules():
    """Optional values may be None; a NON_EMPTY tuple needs an item; NaN is refused;
    bool is not an int; the message names the value and the range."""
    check_value("epochs", None, PositiveInt | None)
    with pytest.raises(ValueError, match=r"epochs must be in \[1, inf\) \(or None\)"):
        check_value("epochs", 0, PositiveInt | None)
    check_value("sets", (), tuple[str, ...])
    with pytest.raises(ValueError, match="non-empty"):
        check_value("sets", (), Annotated[tuple[str, ...], NON_EMPTY])
    with pytest.raises(ValueError, match="finite"):
        check_value("x", float("nan"), Annotated[float, Range(0)])
    with pytest.raises(ValueError, match="an integer"):
        check_value("n", True, PositiveInt)
