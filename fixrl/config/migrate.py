"""The one migration of saved learner configs: a ``config.json`` of any fixrl release
becomes today's options, with the values its run actually used.

A config records ``config_version``. Configs without it (fixrl 0.1.0, and the
development versions before 0.2.0) are version 1. ``migrate`` renames what was
renamed and fills every option the saving release did not have with
``BEFORE[option]``: the value that reproduces how that release behaved without the
option, which is not always today's default (a run from before ``detector_input``
existed read gray images, today's default is colour).

The same table serves the checkpoint fingerprint: an option added after the
fingerprint's format was fixed (``ADDED_AFTER_FINGERPRINT``) is hashed only when it
differs from ``BEFORE``, so checkpoints written before the option existed still
resume.
"""

from __future__ import annotations

CONFIG_VERSION = 2
"""1: no ``config_version`` key (fixrl 0.1.0); 2: the key is written (0.2.0)."""

BEFORE: dict[str, object] = {
    "batch_norm": "all",  # from conv_batch_norm=True, the first learner's BatchNorm
    "shared_trunk": False,  # the first learner had two trunks
    "detector_input": "gray",  # the paper's gray autoencoder input
    "detector_center": "kde",  # the refined argmax of eqs. 5-6
    "detector_floor": False,  # no background floor
    "detection": "autoencoder",
    "impulse_rate": 0.0,
    "impulse_run_length": 1,
    "filter_two_step": False,
    "filter_trim": 0,
    "reward_median_window": 0,
    "eval_sets": ["train", "test"],
    "eval_workers": 0,
    "greedy_eval_every": 0,  # no greedy evaluation during training
    "greedy_eval_episodes": 10,
    "exploration_std_end": None,  # a constant exploration noise
    "exploration_decay_steps": 100_000,
    "n_step": 1,
    "updates_per_step": 1,  # Algorithm 1's one update per env step
    "lr_end_factor": 1.0,  # constant learning rates
    "twin_critics": False,  # the paper's one Q
    "target_noise": 0.0,
    "actor_update_every": 1,
    "trunk": "conv",
    "policy_image_size": 50,  # the paper's 50 x 50 gray input
    "policy_input": "gray",
    "policy_color_augment": False,
    "policy_normalize": False,  # raw intensities
    "policy_fovea_px": 50,  # no fovea was read; the option's default
    "reward_exponent": 1.0,  # eq. 7's affine reward
    "random_steps": 0,  # pi and its noise from the first step
    "object_scales": [1.0],  # the paper's objects at their own sizes
    "export_policy": "",
    "scene": [],  # the paper's scene, which never changed
    "scene_changes": [],
    "adapt_background": False,  # the paper's frozen autoencoders
    "adapt_every": 500,
    "adapt_updates": 1,
    "adapt_batch": 32,
    "adapt_lr": 1e-4,
    "adapt_mask_px": 20.0,
    "adapt_memory": 2000,
    "adapt_trim": 0.0,  # the detection's disc only
    "adapt_hold": False,  # the disc at every detection
    "adapt_pause_drift": 0.0,  # the learner never paused
    "adapt_overlap": False,  # the updates ran in line
    "adapt_drift_reference": "first_frames",
    "adapt_floor_rate": 0.0,  # the floor stayed the pretrained one
    "repretrain_on_change": False,
    "ae_occluders": 0.0,  # the paper's plain reconstruction loss
    "ae_occluder_size": 0.5,
}
"""Each option some saved config may lack, and the value its run used."""

ADDED_AFTER_FINGERPRINT = frozenset(
    {"filter_two_step", "exploration_std_end", "exploration_decay_steps", "n_step"}
    | {"trunk", "scene", "scene_changes", "adapt_background", "adapt_every"}
    | {"adapt_updates", "adapt_batch", "adapt_lr", "adapt_mask_px", "adapt_memory"}
    | {"adapt_floor_rate", "repretrain_on_change", "updates_per_step"}
    | {"twin_critics", "target_noise", "actor_update_every", "policy_image_size"}
    | {"lr_end_factor", "policy_input", "policy_color_augment", "policy_normalize"}
    | {"adapt_trim", "adapt_pause_drift", "adapt_overlap", "adapt_drift_reference"}
    | {"adapt_hold", "policy_fovea_px", "reward_exponent", "random_steps"}
    | {"object_scales", "ae_occluders", "ae_occluder_size"}
)
"""Options that checkpoint fingerprints written before them did not hash."""


def config_version(values: dict) -> int:
    """The format version of a saved config dict."""
    return int(values.get("config_version", 1))


def migrate(values: dict, known: set[str] | frozenset[str]) -> dict:
    """A saved config dict as today's options: ``known`` names today's fields; the
    result has every one of them that the saved dict or ``BEFORE`` provides, and
    nothing else. A config from a newer fixrl, or one that lacks an option every
    release wrote, raises a ``ValueError`` naming it."""
    version = config_version(values)
    if version > CONFIG_VERSION:
        raise ValueError(
            f"the config has config_version {version}, newer than this fixrl's "
            f"{CONFIG_VERSION}: upgrade fixrl to read it"
        )
    out = {k: v for k, v in values.items() if k != "config_version"}
    if version == 1:
        out = _rename_v1(out)
    for name, value in BEFORE.items():
        out.setdefault(name, value)
    lacking = sorted(set(known) - set(out))
    if lacking:
        raise ValueError(
            f"the config lacks {', '.join(lacking)}, which every fixrl release "
            "wrote: it is not a fixrl learner config (or it was edited by hand)"
        )
    return {k: v for k, v in out.items() if k in known}


def _rename_v1(values: dict) -> dict:
    """``conv_batch_norm`` (bool) became ``batch_norm`` ("all" / "head" / ...)."""
    out = dict(values)
    if "conv_batch_norm" in out:
        out["batch_norm"] = "all" if out.pop("conv_batch_norm") else "head"
    return out
