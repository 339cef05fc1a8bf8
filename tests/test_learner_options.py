"""Every learner option is checked before any work starts: a wrong type, a value
outside its choices or its range fails with the option, the value and the fix."""

import dataclasses
import math

import pytest
from conftest import load_recipe

from fixrl.config.learner import (
    LearnerConfig,
    learner_config,
    parse_learner_args,
    validate,
)
from fixrl.options import Range

ddpg_filtered = load_recipe("ddpg_filtered")

BAD = {
    "reward": "magic",
    "scene": ("brightness=2",),
    "scene_changes": ("50000:light_intensity=-1",),
    "adapt_background": "yes",
    "adapt_every": 0,
    "adapt_updates": -1,
    "adapt_batch": 0,
    "adapt_lr": 0.0,
    "adapt_mask_px": -1.0,
    "adapt_memory": 0,
    "adapt_trim": 1.0,
    "adapt_pause_drift": -1.0,
    "adapt_overlap": "yes",
    "adapt_hold": "yes",
    "adapt_drift_reference": "yesterday",
    "adapt_floor_rate": 1.5,
    "repretrain_on_change": "yes",
    "total_steps": -5,
    "episode_steps": 0,
    "batch_size": 1,
    "exploration_std": math.nan,
    "exploration_std_end": -0.1,
    "exploration_decay_steps": 0,
    "max_step_rad": 0.0,
    "gamma": 1.5,
    "n_step": 0,
    "updates_per_step": 0,
    "twin_critics": "yes",
    "target_noise": 0.5,  # above max_step_rad, the action bound
    "actor_update_every": 0,
    "target_update_every": 0,
    "critic_lr": 0.0,
    "actor_lr": -1e-4,
    "lr_end_factor": 0.0,
    "actor_optimizer": "rmsprop",
    "buffer_size": 0,
    "learning_starts": -1,
    "random_steps": 3,  # not a multiple of frames_per_batch (5)
    "frames_per_batch": 0,
    "n_gp": 0,
    "detector_input": "hsv",
    "detector_center": "max",
    "detector_floor": "yes",
    "filter_threshold_px": -1.0,
    "filter_per_camera": 1,
    "filter_two_step": "false",
    "vergence_penalty": None,
    "reward_exponent": 1.5,
    "detection": "oracle",
    "impulse_rate": 1.0,
    "impulse_run_length": 0,
    "image_size": 8,
    "policy_image_size": 400,
    "policy_input": "hsv",
    "policy_color_augment": "yes",
    "policy_normalize": 1,
    "policy_fovea_px": 4,
    "eval_episodes": 0,
    "eval_sets": (),
    "object_scales": (0.0,),
    "video_episodes": -1,
    "eval_workers": -2,
    "greedy_eval_every": -1,
    "greedy_eval_episodes": 0,
    "checkpoint_every": 0,
    "log_every": 0,
    "seed": -1,
    "device": "gpu",
    "threads": 0,
    "batch_norm": "some",
    "trunk": "resnet",
    "shared_trunk": "true",
    "collector": "ray",
    "run_dir": 5,
    "resume": "no",
    "eval_only": 1,
    "checkpoint": 3,
    "export_policy": None,
    "wandb": "off",
    "progress": 0,
    "ae_grid": 1,
    "ae_epochs": -1,
    "ae_occluders": -0.5,
    "ae_occluder_size": 2.0,
    "stop_after": -1,
    "filter_trim": -1,
    "gp_likelihood": "laplace",
    "critic_loss": "huber",
    "reward_median_window": 1,
}


def test_the_table_of_bad_values_covers_every_option():
    """A new option cannot be added without a bad value here."""
    assert set(BAD) == {f.name for f in dataclasses.fields(LearnerConfig)}


@pytest.mark.parametrize("name", sorted(BAD))
def test_every_option_refuses_a_bad_value(name, tmp_path):
    """The message names the option, its flag and the value; nothing is written."""
    run = tmp_path / "run"
    cfg = dataclasses.replace(
        learner_config("tiny", run_dir=str(run)), **{name: BAD[name]}
    )
    with pytest.raises(ValueError) as err:
        ddpg_filtered.main(cfg)
    message = str(err.value)
    assert name in message and repr(BAD[name]) in message, message
    assert not run.exists()


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--gamma", "1.5"], "gamma"),
        (["--total-steps", "-5"], "total_steps"),
        (["--exploration-std", "nan"], "exploration_std"),
        (["--eval-sets", "train", "missing.json"], "eval_sets"),
    ],
)
def test_the_command_line_refuses_at_parse_time(argv, option):
    """The learner's parser validates what it builds."""
    with pytest.raises(ValueError, match=option):
        parse_learner_args(argv)


def test_defaults_and_presets_are_valid():
    """The paper's defaults and every preset pass the checks they set."""
    for preset in (None, "quick", "tiny"):
        validate(learner_config(preset))


def test_range_bounds_and_text():
    """Closed and open bounds, and the interval as the messages print it."""
    unit = Range(0, 1, high_open=True)
    assert 0 in unit and 0.5 in unit and 1 not in unit and -0.1 not in unit
    assert str(unit) == "[0, 1)" and str(Range(1)) == "[1, inf)"
    assert (
        0 not in Range(0, low_open=True) and str(Range(0, low_open=True)) == "(0, inf)"
    )


def test_options_that_need_another_option_name_it():
    """The colour augmentation needs the colour policy input; a gray policy input of
    another size needs a detector that does not read it; pausing on the drift
    needs the adaptive background and a ratio above 1; the drift against the
    pretrained scene needs the background floor."""
    base = learner_config("tiny")
    with pytest.raises(ValueError, match="needs --policy-input rgb"):
        validate(dataclasses.replace(base, policy_color_augment=True))
    with pytest.raises(ValueError, match="needs the colour detector"):
        validate(
            dataclasses.replace(
                base, policy_input="gray", policy_image_size=64, detector_input="gray"
            )
        )
    validate(dataclasses.replace(base, policy_input="rgb", policy_color_augment=True))
    with pytest.raises(ValueError, match="needs --policy-input fovea"):
        validate(dataclasses.replace(base, policy_fovea_px=24))
    with pytest.raises(ValueError, match="exceeds the camera image"):
        validate(dataclasses.replace(base, policy_input="fovea", policy_fovea_px=100))
    validate(dataclasses.replace(base, policy_input="fovea", policy_fovea_px=24))
    with pytest.raises(ValueError, match="needs --adapt-background and a ratio above"):
        validate(dataclasses.replace(base, adapt_pause_drift=2.0))
    sync = dataclasses.replace(base, collector="sync", adapt_background=True)
    with pytest.raises(ValueError, match="needs --adapt-background and a ratio above"):
        validate(dataclasses.replace(sync, adapt_pause_drift=0.9))
    validate(dataclasses.replace(sync, adapt_pause_drift=1.5))
    with pytest.raises(ValueError, match="add --adapt-background"):
        validate(dataclasses.replace(base, adapt_hold=True))
    validate(dataclasses.replace(sync, adapt_hold=True))
    floorless = dataclasses.replace(sync, detector_floor=False)
    with pytest.raises(ValueError, match="--adapt-drift-reference first_frames"):
        validate(dataclasses.replace(floorless, adapt_drift_reference="pretraining"))
    validate(floorless)


def test_every_sweep_case_is_a_valid_command_line():
    """Each case of recipes/ablation_noise.py parses and validates as the learner's
    options, so that no sweep fails at its n-th run."""
    from fixrl.experiments.cases import CASES

    for name, argv in CASES.items():
        cfg = parse_learner_args(list(argv))
        validate(cfg)
        assert cfg.reward in ("filtered", "noisy", "supervised"), name
