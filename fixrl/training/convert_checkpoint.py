"""Convert a trusted checkpoint of fixrl 0.1 into one that loads with no code run.

fixrl 0.1 stored NumPy's RNG state as a pickled ``ndarray``, which
``torch.load(weights_only=True)`` refuses. This command unpickles ``state.pt`` in
full, which can run code from the file, so it does so only with ``--trust``; it then
stores that state as tensors and plain values (the same stream, exactly), records
the run's network settings when its ``config.json`` is beside the checkpoint, and
rewrites the manifest's checksums. The buffer is left as it is (its side files are
checked on load).

    python -m fixrl.training.convert_checkpoint --trust runs/x/checkpoint
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

from fixrl.cli import POSITIONAL, parse, usage_error
from fixrl.config.saved import load_learner_config
from fixrl.training.checkpoint import (
    MANIFEST,
    STATE,
    CheckpointError,
    UnsafeCheckpoint,
    checksums,
    load_state,
    verify_checkpoint,
)
from fixrl.training.policy_file import policy_settings
from fixrl.training.run_folder import CONFIG


def safe_numpy_state(legacy: tuple) -> dict:
    """``np.random.get_state()``'s legacy tuple as ``numpy_rng_state``'s dict."""
    name, key, pos, has_gauss, gauss = legacy
    return {
        "bit_generator": str(name),
        "state": {"key": torch.from_numpy(np.asarray(key, np.int64)), "pos": int(pos)},
        "has_gauss": int(has_gauss),
        "gauss": float(gauss),
    }


def convert(folder: Path) -> dict:
    """Rewrite ``folder``'s state and manifest; returns the new manifest."""
    folder = Path(folder)
    manifest = verify_checkpoint(folder)  # damaged files are not converted
    try:
        load_state(folder / STATE)
    except UnsafeCheckpoint:
        pass
    else:
        raise CheckpointError(f"{folder / STATE} already loads safely: nothing to do")
    state = torch.load(folder / STATE, map_location="cpu", weights_only=False)
    if isinstance(state["rng"]["numpy"], tuple):
        state["rng"]["numpy"] = safe_numpy_state(state["rng"]["numpy"])
    tmp = folder / (STATE + ".tmp")
    torch.save(state, tmp)
    load_state(tmp)  # anything else unsafe is refused before the file is replaced
    tmp.replace(folder / STATE)
    config = folder.parent / CONFIG
    if "policy" not in manifest and config.is_file():
        manifest["policy"] = policy_settings(load_learner_config(config))
    manifest["files"] = checksums(folder)
    (folder / MANIFEST).write_text(json.dumps(manifest))
    return manifest


@dataclass(frozen=True)
class ConvertOptions:
    """The command line of ``python -m fixrl.training.convert_checkpoint``."""

    checkpoint: Annotated[Path, POSITIONAL]
    """A run's checkpoint folder."""
    trust: bool = False
    """Confirm that you trust the file (required: it is unpickled in full)."""


PROG = "python -m fixrl.training.convert_checkpoint"


def main(argv: list[str] | None = None) -> None:
    args = parse(
        ConvertOptions,
        argv,
        prog=PROG,
        description="Convert a fixrl 0.1 checkpoint folder so that it loads with\n"
        "torch.load(weights_only=True). Reading the old file can run code from it:\n"
        "convert only checkpoints you trust.",
    )
    if not args.trust:
        usage_error(
            ConvertOptions,
            "refusing to unpickle "
            f"{args.checkpoint / STATE} without --trust: it can run code; pass "
            "--trust only for a checkpoint you made or whose source you trust",
            prog=PROG,
        )
    manifest = convert(args.checkpoint)
    print(f"converted {args.checkpoint} (step {manifest['step']})")


if __name__ == "__main__":
    main()
