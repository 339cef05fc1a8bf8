"""A policy that is safe to share: the actor's weights and what rebuilds its network.

A policy file (``export_policy``) holds the format tag, the learner options that
shape pi's network and what it observes (``POLICY_OPTIONS``) and the actor's
``state_dict``: no critic, optimizer, buffer or RNG state. It is read with
``torch.load(weights_only=True)``, so loading it runs no code from it.

A policy trained with a detector that changed during its run
(``--adapt-background``, ``--repretrain-on-change``) and that reads the detector's
error maps (``--policy-input anomaly``) carries that detector too (``detector_of``):
its autoencoders' weights and floor maps, tensors only.

``policy_settings_of`` reads those options from a policy file or from a run's
checkpoint folder (its manifest; a converted checkpoint of fixrl 0.1 falls back on
the run's ``config.json``), and ``load_policy`` loads either into an ``Agent`` whose
network was built with the same options; with other options it refuses, naming both
values, instead of loading weights into the wrong network.

    python -m fixrl.training.policy_file runs/x/checkpoint policy.pt
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import torch
from torchrl.data import Bounded

from fixrl.cli import POSITIONAL, parse
from fixrl.config.learner import ANOMALY_INPUTS, LearnerConfig
from fixrl.config.saved import load_learner_config
from fixrl.ddpg.agent import Agent
from fixrl.training.checkpoint import (
    MANIFEST,
    CheckpointError,
    load_checkpoint,
    load_state,
    read_manifest,
)
from fixrl.training.run_folder import CONFIG

POLICY_FORMAT = "fixrl-policy"
POLICY_VERSION = 1
POLICY_OPTIONS = (
    "image_size",
    "policy_input",
    "policy_image_size",
    "policy_normalize",
    "policy_fovea_px",
    "max_step_rad",
    "batch_norm",
    "trunk",
    "shared_trunk",
)
"""Learner options that shape pi's network or its input: the camera image side, the
images pi reads, their side, whether they are standardised, the fovea's side, the
action bound, BatchNorm's placement, the trunk and whether pi reads Q's trunk."""
LATER_POLICY_OPTIONS = {
    "trunk": "conv",
    "policy_image_size": 50,
    "policy_input": "gray",
    "policy_normalize": False,
    "policy_fovea_px": 50,
}
"""Options added after policies were first recorded, with the value those had."""


def policy_settings(cfg: LearnerConfig) -> dict:
    """The ``POLICY_OPTIONS`` of a learner config, as plain values."""
    return {name: getattr(cfg, name) for name in POLICY_OPTIONS}


def policy_settings_of(path: Path) -> dict:
    """The ``POLICY_OPTIONS`` a policy file or a run's checkpoint folder was made
    with; ``CheckpointError`` when it records none."""
    path = Path(path)
    if path.is_file():
        settings = _read_policy_file(path)["settings"]
    elif (path / MANIFEST).is_file() and "policy" in read_manifest(path):
        settings = read_manifest(path)["policy"]
    elif (path.parent / CONFIG).is_file():  # a converted 0.1 checkpoint
        settings = policy_settings(load_learner_config(path.parent / CONFIG))
    else:
        raise CheckpointError(
            f"{path} is neither a policy file nor a run's checkpoint folder that "
            f"records its network settings (its {MANIFEST} or the run's config.json)"
        )
    settings = {**LATER_POLICY_OPTIONS, **settings}
    if sorted(settings) != sorted(POLICY_OPTIONS):
        raise CheckpointError(
            f"{path} records the network settings {sorted(settings)}, expected "
            f"{sorted(POLICY_OPTIONS)}"
        )
    return settings


def with_policy_settings(cfg: LearnerConfig, settings: dict) -> LearnerConfig:
    """``cfg`` with the policy's own network settings; each one that replaces a
    value of ``cfg`` is printed with both values."""
    changed = {k: v for k, v in settings.items() if getattr(cfg, k) != v}
    for name, value in changed.items():
        flag = "--" + name.replace("_", "-")
        print(
            f"{flag}: the policy was trained with {value!r}; using it instead of "
            f"{getattr(cfg, name)!r}"
        )
    return dataclasses.replace(cfg, **changed)


def export_policy(agent: Agent, path: Path, detector: dict | None = None) -> Path:
    """Write the actor's weights and network settings of ``agent`` to ``path``, and
    the run's ``detector`` when pi reads its maps (``detector_of``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "settings": policy_settings(agent.cfg),
        "actor": agent.actor_net.state_dict(),
    }
    if detector is not None and agent.cfg.policy_input in ANOMALY_INPUTS:
        payload["detector"] = detector
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_policy(agent: Agent, path: Path) -> None:
    """Load the actor of a policy file, or the whole agent of a run's checkpoint
    folder, into ``agent``; refuses one made with other network settings."""
    path = Path(path)
    settings, mine = policy_settings_of(path), policy_settings(agent.cfg)
    wrong = {k: (v, mine[k]) for k, v in settings.items() if mine[k] != v}
    if wrong:
        named = ", ".join(
            f"--{k.replace('_', '-')} {theirs!r} (this network: {ours!r})"
            for k, (theirs, ours) in wrong.items()
        )
        raise CheckpointError(
            f"the policy at {path} was trained with {named}: build the agent with "
            "its settings (`--eval-only` reads them from the policy)"
        )
    try:
        if path.is_file():
            agent.actor_net.load_state_dict(_read_policy_file(path)["actor"])
        else:
            agent.load_state_dict(load_checkpoint(path, buffer=None)["agent"])
    except CheckpointError:
        raise
    except (RuntimeError, KeyError, ValueError) as err:
        raise CheckpointError(
            f"the weights at {path} do not fit the network of its settings "
            f"{settings}: {str(err).splitlines()[0]}"
        ) from None


def detector_of(path: Path) -> dict | None:
    """The detector a policy file or a run's checkpoint folder records
    (``detector_state``: a run whose detector changed); None: the pretrained one."""
    path = Path(path)
    if path.is_file():
        return _read_policy_file(path).get("detector")
    return load_checkpoint(path, buffer=None).get("detector")


def agent_for(path: Path, cfg: LearnerConfig | None = None) -> Agent:
    """An agent with the network of the policy at ``path`` (``cfg``'s other options,
    default the learner's) and its weights, in eval mode."""
    cfg = dataclasses.replace(cfg or LearnerConfig(), **policy_settings_of(path))
    bound = cfg.max_step_rad
    agent = Agent(cfg, Bounded(-bound, bound, (3,), dtype=torch.float32))
    load_policy(agent, path)
    agent.eval_mode()
    return agent


def _read_policy_file(path: Path) -> dict:
    payload = load_state(path)
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise CheckpointError(
            f"{path} is not a fixrl policy file (write one with --export-policy or "
            "`python -m fixrl.training.policy_file CHECKPOINT OUT`)"
        )
    if payload.get("version") != POLICY_VERSION:
        raise CheckpointError(
            f"{path} is a policy file of version {payload.get('version')}; this "
            f"release reads version {POLICY_VERSION}"
        )
    return payload


@dataclasses.dataclass(frozen=True)
class ExportOptions:
    """The command line of ``python -m fixrl.training.policy_file``."""

    checkpoint: Annotated[Path, POSITIONAL]
    """A run's checkpoint folder."""
    out: Annotated[Path, POSITIONAL]
    """The policy file to write."""


def main(argv: list[str] | None = None) -> Path:
    args = parse(
        ExportOptions,
        argv,
        prog="python -m fixrl.training.policy_file",
        description="Export the policy of a run's checkpoint folder as a small file\n"
        "that is safe to share (actor weights and network settings only).",
    )
    agent = agent_for(args.checkpoint)
    out = export_policy(agent, args.out, detector_of(args.checkpoint))
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    return out


if __name__ == "__main__":
    main()
