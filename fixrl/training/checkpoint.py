"""Atomic checkpoints of a training run: write a fresh folder, then swap it in.

A checkpoint folder holds ``state.pt`` (networks, target, optimizers, filter state,
RNG states, counters), ``buffer/`` (``ReplayBuffer.dumps``) and, written last,
``manifest.json``; a folder without a valid manifest is incomplete and refused.
"""

from __future__ import annotations

import json
import random
import shutil
from pathlib import Path

import numpy as np
import torch

MANIFEST = "manifest.json"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete, corrupt or from another config."""


def rng_state() -> dict:
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def save_checkpoint(
    path: Path, state: dict, buffer, fingerprint: str, step: int, **info
) -> None:
    """Write ``path`` atomically: a crash mid-write leaves the previous checkpoint."""
    path = Path(path)
    tmp, old = path.with_name(path.name + ".tmp"), path.with_name(path.name + ".old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save(state, tmp / "state.pt")
    buffer.dumps(tmp / "buffer")
    manifest = {"step": step, "fingerprint": fingerprint, **info}
    (tmp / MANIFEST).write_text(json.dumps(manifest))
    if path.exists():
        shutil.rmtree(old, ignore_errors=True)
        path.rename(old)
    tmp.rename(path)
    shutil.rmtree(old, ignore_errors=True)


def read_manifest(path: Path, fingerprint: str | None = None) -> dict:
    """The manifest of a complete checkpoint; raises ``CheckpointError`` otherwise."""
    path = Path(path)
    if not (path / MANIFEST).is_file():
        old = path.with_name(path.name + ".old")
        hint = f" (an older one is at {old})" if (old / MANIFEST).is_file() else ""
        raise CheckpointError(
            f"no complete checkpoint at {path}: {MANIFEST} missing{hint}; "
            "start a fresh run without --resume"
        )
    try:
        manifest = json.loads((path / MANIFEST).read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"corrupt manifest in {path}: {err}") from None
    if fingerprint is not None and manifest.get("fingerprint") != fingerprint:
        raise CheckpointError(
            f"checkpoint {path} was written by a run with another configuration "
            f"(fingerprint {manifest.get('fingerprint')} != {fingerprint}); "
            "resume with the "
            "same options, or start a new run folder"
        )
    return manifest


def load_checkpoint(path: Path, buffer, fingerprint: str | None = None) -> dict:
    """Load ``state.pt`` (and the buffer, if given) of a complete checkpoint."""
    path = Path(path)
    read_manifest(path, fingerprint)
    try:
        state = torch.load(path / "state.pt", weights_only=False)
    except Exception as err:  # torch raises several types for a damaged file
        raise CheckpointError(
            f"corrupt checkpoint {path / 'state.pt'}: {err}"
        ) from None
    if buffer is not None:
        buffer.loads(path / "buffer")
    return state
