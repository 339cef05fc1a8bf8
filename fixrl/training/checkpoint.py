"""Checkpoints of a training run: the latest and the previous one, both verified.

A checkpoint folder holds ``state.pt`` (networks, target, optimizers, filter state,
RNG states, counters), ``buffer/`` (``ReplayBuffer.dumps``) and, written last,
``manifest.json`` with a CRC-32 of every file. ``save_checkpoint`` writes a fresh
folder, reads it back (checksums, ``torch.load``), and only then turns the latest
checkpoint into the previous one (``<name>.prev``) and the new folder into the latest:
a kill at any moment leaves at least one complete checkpoint, and a full disk stops
the run with a clear error before or while writing, never with a broken latest one.
``resume_checkpoint`` falls back to the previous checkpoint, with a warning, when the
latest is missing or fails its checksums.

Loading runs no code from the files (a checkpoint may come from someone else):
``state.pt`` holds only tensors and plain Python values and is read with
``torch.load(weights_only=True)``; the replay buffer's pickled side files must be
plain data (``check_buffer_files``) before TorchRL's ``loads`` reads them. A state
written by fixrl 0.1 (NumPy's RNG state as a pickled ``ndarray``) is refused with the
command that converts a trusted one once (``fixrl.training.convert_checkpoint``).
"""

from __future__ import annotations

import errno
import io
import json
import pickle
import random
import re
import shutil
import warnings
import zlib
from pathlib import Path

import numpy as np
import torch

MANIFEST = "manifest.json"
STATE = "state.pt"
CHUNK = 1 << 20  # bytes read at a time for the checksums


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete, corrupt or from another config."""


class CheckpointMismatch(CheckpointError):
    """A complete checkpoint written by a run with another configuration."""


class UnsafeCheckpoint(CheckpointError):
    """A checkpoint whose files would run code or build objects when loaded."""


CONVERT_COMMAND = "python -m fixrl.training.convert_checkpoint --trust"
BUFFER_DATA_SUFFIXES = frozenset({".memmap", ".json"})
"""Buffer files TorchRL reads as raw arrays or JSON (no unpickling)."""
BUFFER_TORCH_SUFFIXES = frozenset({".pt", ".t"})
BUFFER_PICKLE_SUFFIXES = frozenset({".pkl", ".pickle"})


def numpy_rng_state() -> dict:
    """NumPy's global MT19937 state as plain values and a tensor (what
    ``weights_only=True`` loads); ``set_numpy_rng_state`` inverts it exactly."""
    state = np.random.get_state(legacy=False)
    key = state["state"]["key"]  # uint32: stored as int64, converted back exactly
    state["state"] = {
        "key": torch.from_numpy(key.astype(np.int64)),
        "pos": int(state["state"]["pos"]),
    }
    return state


def set_numpy_rng_state(state: dict) -> None:
    key = state["state"]["key"].numpy().astype(np.uint32)
    np.random.set_state({**state, "state": {"key": key, "pos": state["state"]["pos"]}})


def rng_state() -> dict:
    return {
        "python": random.getstate(),
        "numpy": numpy_rng_state(),
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    set_numpy_rng_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def load_state(file: Path) -> dict:
    """``torch.load(file, weights_only=True)``: tensors and plain values only.

    A file that holds other objects is refused with ``UnsafeCheckpoint``, naming the
    first one and, as fixrl 0.1 wrote NumPy's RNG state as an ``ndarray``, the
    command that converts a trusted checkpoint of that release."""
    file = Path(file)
    try:
        return torch.load(file, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        found = re.search(r"GLOBAL ([\w.]+)", str(err))
        what = found.group(1) if found else "objects other than tensors"
        raise UnsafeCheckpoint(
            f"refused {file}: it holds {what}, which torch.load(weights_only=True) "
            "does not build (loading it could run code from the file). A checkpoint "
            "written by fixrl 0.1 stores NumPy's RNG state that way; if the file is "
            "yours or you trust where it came from, convert it once with "
            f"`{CONVERT_COMMAND} {file.parent}`; otherwise do not load it"
        ) from None


class _PlainDataUnpickler(pickle.Unpickler):
    """An unpickler that builds no class and calls no function."""

    def find_class(self, module: str, name: str):
        raise pickle.UnpicklingError(f"global {module}.{name}")


def check_buffer_files(folder: Path) -> None:
    """Refuse a replay-buffer folder that TorchRL's ``loads`` could not read safely:
    a pickled side file that is not plain data (TorchRL unpickles its prefetch state
    with ``pickle.load``), a torch file that ``weights_only=True`` refuses, or a file
    of an unknown kind."""
    for file in sorted(p for p in Path(folder).rglob("*") if p.is_file()):
        suffix = file.suffix
        if suffix in BUFFER_DATA_SUFFIXES:
            continue  # raw arrays or JSON
        if suffix in BUFFER_TORCH_SUFFIXES:
            # TorchRL loads these with torch.load's default, which an environment
            # variable can turn unsafe: check them here whatever it is
            load_state(file)
            continue
        if suffix not in BUFFER_PICKLE_SUFFIXES:
            raise UnsafeCheckpoint(
                f"refused {folder}: unexpected file {file.name} in a replay buffer "
                "(fixrl writes only .memmap, .json, .pt/.t and plain-data pickles)"
            )
        try:
            _PlainDataUnpickler(io.BytesIO(file.read_bytes())).load()
        except Exception as err:  # any failure: not plain data we can read safely
            raise UnsafeCheckpoint(
                f"refused {file}: a pickle that is not plain data ({err}); "
                "loading it could run code from the file"
            ) from None


def previous_path(path: Path) -> Path:
    """Where the checkpoint before the latest one is kept."""
    return Path(path).with_name(Path(path).name + ".prev")


def checksums(folder: Path, skip: str | None = None) -> dict[str, int]:
    """CRC-32 of every file under ``folder`` but the manifest (and those whose
    relative path starts with ``skip``), by relative path."""
    sums = {}
    for file in sorted(p for p in Path(folder).rglob("*") if p.is_file()):
        rel = file.relative_to(folder).as_posix()
        if rel == MANIFEST or (skip is not None and rel.startswith(skip)):
            continue
        crc = 0
        with open(file, "rb") as f:
            while chunk := f.read(CHUNK):
                crc = zlib.crc32(chunk, crc)
        sums[rel] = crc
    return sums


def folder_bytes(folder: Path) -> int:
    """Bytes of the files under ``folder`` (0 if it does not exist)."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())


def _gb(n: int) -> str:
    return f"{n / 1e9:.2f} GB"


def check_free_space(path: Path) -> None:
    """Refuse to start a checkpoint that cannot fit: the new one needs about the
    latest one's size (it grows with the buffer; 10 % margin) beside the latest and
    the previous ones. Nothing is checked before the first checkpoint."""
    path = Path(path)
    needed = int(1.1 * folder_bytes(path))
    if not needed:
        return
    free = shutil.disk_usage(path.parent).free
    if free < needed:
        raise CheckpointError(
            f"not enough disk space for the next checkpoint in {path.parent}: it "
            f"needs about {_gb(needed)} (the last one's size), {_gb(free)} are "
            f"free. The last checkpoint {path} is intact: free some space (or move "
            "the run folder to a larger disk) and continue with --resume"
        )


def save_checkpoint(
    path: Path, state: dict, buffer, fingerprint: str, step: int, **info
) -> None:
    """Write, verify, then install ``path``; the one it replaces becomes ``.prev``.

    A disk that fills up meanwhile (or is too full to begin: ``check_free_space``)
    raises ``CheckpointError``; the partly written folder is removed first, so the
    run's logs can still record why it stopped, and the latest checkpoint stays."""
    path = Path(path)
    tmp, prev = path.with_name(path.name + ".tmp"), previous_path(path)
    shutil.rmtree(tmp, ignore_errors=True)
    check_free_space(path)
    tmp.mkdir(parents=True)
    try:
        torch.save(state, tmp / STATE)
        buffer.dumps(tmp / "buffer")
    except OSError as err:
        written = folder_bytes(tmp)
        shutil.rmtree(tmp, ignore_errors=True)
        if err.errno != errno.ENOSPC:
            raise
        raise CheckpointError(
            f"the disk filled up while writing the checkpoint of step {step} at "
            f"{tmp} ({_gb(written)} written, removed again): free some space (or "
            "move the run folder to a larger disk) and continue with --resume; "
            f"the last checkpoint {path} is intact"
        ) from err
    # read back what was written: the checksums, and a state that loads
    files = checksums(tmp)
    if load_state(tmp / STATE).get("step", step) != step:
        raise CheckpointError(f"checkpoint {tmp} did not read back as step {step}")
    manifest = {"step": step, "fingerprint": fingerprint, **info, "files": files}
    (tmp / MANIFEST).write_text(json.dumps(manifest))
    if path.exists():
        shutil.rmtree(prev, ignore_errors=True)
        path.rename(prev)
    tmp.rename(path)


def read_manifest(path: Path, fingerprint: str | None = None) -> dict:
    """The manifest of a complete checkpoint; raises ``CheckpointError`` otherwise
    (``CheckpointMismatch`` when it comes from another configuration)."""
    path = Path(path)
    if not (path / MANIFEST).is_file():
        prev = previous_path(path)
        hint = f" (an older one is at {prev})" if (prev / MANIFEST).is_file() else ""
        raise CheckpointError(
            f"no complete checkpoint at {path}: {MANIFEST} missing{hint}; "
            "start a fresh run without --resume"
        )
    try:
        manifest = json.loads((path / MANIFEST).read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"corrupt manifest in {path}: {err}") from None
    if fingerprint is not None and manifest.get("fingerprint") != fingerprint:
        raise CheckpointMismatch(
            f"checkpoint {path} was written by a run with another configuration "
            f"(fingerprint {manifest.get('fingerprint')} != {fingerprint}); "
            "resume with the same options, or start a new run folder"
        )
    return manifest


def verify_checkpoint(
    path: Path, fingerprint: str | None = None, *, buffer: bool = True
) -> dict:
    """The manifest, once every file matches its checksum (manifests written before
    checksums existed are taken as they are). ``buffer=False`` leaves the replay
    buffer's files out: what a caller that reads only the state (an evaluation, a
    study) needs, also after a finished run's buffer was deleted to free disk."""
    manifest = read_manifest(path, fingerprint)
    expected = manifest.get("files")
    if expected is not None:
        skip = None if buffer else "buffer/"
        found = checksums(path, skip)
        if skip is not None:
            expected = {f: v for f, v in expected.items() if not f.startswith(skip)}
        bad = sorted(
            f for f in expected.keys() | found.keys() if expected.get(f) != found.get(f)
        )
        if bad:
            raise CheckpointError(
                f"corrupt checkpoint {path}: {len(bad)} file(s) missing or changed "
                f"since it was written ({', '.join(bad[:3])})"
            )
    return manifest


def load_checkpoint(path: Path, buffer, fingerprint: str | None = None) -> dict:
    """Load ``state.pt`` (and the buffer, if given) of a verified checkpoint, running
    no code from either (``UnsafeCheckpoint`` otherwise)."""
    path = Path(path)
    verify_checkpoint(path, fingerprint, buffer=buffer is not None)
    try:
        state = load_state(path / STATE)
    except UnsafeCheckpoint:
        raise
    except Exception as err:  # torch raises several types for a damaged file
        raise CheckpointError(f"corrupt checkpoint {path / STATE}: {err}") from None
    if buffer is not None:
        check_buffer_files(path / "buffer")
        buffer.loads(path / "buffer")
    return state


def resume_checkpoint(path: Path, buffer, fingerprint: str) -> dict | None:
    """The state of the latest usable checkpoint at ``path`` (None: there is none).

    A latest checkpoint that is missing or corrupt is set aside as ``<name>.corrupt``
    with a warning and the previous one takes its place; another configuration's
    checkpoint (``CheckpointMismatch``) or one that would run code
    (``UnsafeCheckpoint``) is refused, never skipped.
    """
    path, prev = Path(path), previous_path(path)
    if not (path.exists() or prev.exists()):
        return None
    try:
        return load_checkpoint(path, buffer, fingerprint)
    except (CheckpointMismatch, UnsafeCheckpoint):
        raise
    except CheckpointError as err:
        if not (prev / MANIFEST).is_file():
            raise
        warnings.warn(
            f"{err}\n-> resuming from the previous checkpoint {prev} instead",
            stacklevel=2,
        )
    state = load_checkpoint(prev, buffer, fingerprint)
    if path.exists():
        corrupt = path.with_name(path.name + ".corrupt")
        shutil.rmtree(corrupt, ignore_errors=True)
        path.rename(corrupt)
    prev.rename(path)
    return state
