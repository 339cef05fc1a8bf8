"""Train one ``TiedAutoencoder`` per camera on its database with Adam (SII-C1a).

Checkpoints go to ``cache_dir()/autoencoders/<scene_hash>/<camera>.pt`` (gray, the
paper's) or ``.../<scene_hash>/rgb/<camera>.pt`` (colour) with the state_dict, the
model config, the scene hash, the grid and the train/val MSE. ``load_autoencoders``
refuses missing, stale or wrong-input ones with the command that makes them.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from tqdm.auto import tqdm

from fixrl.envs.scene_variation import SceneConfig
from fixrl.models.autoencoder import AutoencoderConfig, TiedAutoencoder
from fixrl.options import (
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Range,
    check_fields,
)
from fixrl.pretrain.data import (
    CAMERAS,
    GRID,
    GridSpec,
    cache_dir,
    load_or_build_database,
)
from fixrl.transforms.anomaly import channel_error
from fixrl.transforms.background import BackgroundErrors
from fixrl.transforms.grayscale import CHANNELS, check_detector_input

COMMAND = "python -m fixrl.pretrain"


@dataclass(frozen=True)
class PretrainConfig:
    """Settings of ``python -m fixrl.pretrain``."""

    grid: GridSpec = field(default_factory=GridSpec)
    """The per-camera (pan, tilt) grid and image sizes of the databases."""
    model: AutoencoderConfig = field(default_factory=AutoencoderConfig)
    """Autoencoder sizes (``image_size`` and ``channels`` follow ``grid``)."""
    epochs: PositiveInt | None = None
    """Passes over the training split (None: the input's, ``INPUT_DEFAULTS``)."""
    batch_size: PositiveInt | None = None
    """Images per Adam step (None: the input's default)."""
    lr: PositiveFloat = 3e-3
    """Adam learning rate, cosine-annealed to 5 % of it."""
    warmup_steps: NonNegativeInt | None = None
    """Adam steps of linear learning-rate warm-up before the cosine decay (None: the
    input's default)."""
    val_fraction: Annotated[float, Range(0, 1, low_open=True, high_open=True)] = 0.1
    """Held-out share of each database (random views, not a grid block)."""
    seed: Annotated[int, Range(0, 2**32 - 1)] = 0
    """Seeds the split, the initialisation and the batch order."""
    threads: PositiveInt = 1
    """torch intra-op threads. 1: on a shared 2-core machine two threads collapse
    when another job holds a core (docs/reward.md)."""
    cache: str | Path | None = None
    """Cache folder (default ``$FIXRL_CACHE`` or ``~/.cache/fixrl``)."""
    progress: bool = True
    """tqdm progress bars."""

    def __post_init__(self) -> None:
        check_fields(self)  # grid and model check themselves

    def resolved(self) -> PretrainConfig:
        """This config with the unset training settings of its input filled in."""
        defaults = INPUT_DEFAULTS[self.grid.detector_input]
        unset = {k: v for k, v in defaults.items() if getattr(self, k) is None}
        return replace(self, **unset)


# Training settings per detector input. gray: the settings of the earlier releases.
# rgb: at lr 3e-3 without warm-up the colour autoencoder collapsed to the mean image
# within the first epoch (val MSE flat at the data variance); one epoch of warm-up
# fixes it, and batches of 128 halve the time per epoch (docs/reward.md).
INPUT_DEFAULTS = {
    "gray": {"epochs": 40, "batch_size": 32, "warmup_steps": 0},
    "rgb": {"epochs": 30, "batch_size": 128, "warmup_steps": 70},
}


def checkpoint_dir(
    scene_hash: str,
    cache: str | os.PathLike | None = None,
    detector_input: str = "gray",
) -> Path:
    """Folder of a scene's autoencoders; colour ones in its ``rgb/`` subfolder."""
    folder = cache_dir(cache) / "autoencoders" / scene_hash
    return folder if check_detector_input(detector_input) == "gray" else folder / "rgb"


def pretrain_command(detector_input: str = "gray") -> str:
    """The command that makes a scene's autoencoders of that input."""
    return COMMAND if detector_input == "gray" else f"{COMMAND} --detector-input rgb"


@torch.no_grad()
def evaluate_mse(
    model: TiedAutoencoder, images: torch.Tensor, batch: int = 1000
) -> float:
    """Mean squared reconstruction error over (N, C, S, S) images."""
    model.eval()
    total = sum(float(((model(x) - x) ** 2).sum()) for x in images.split(batch))
    return total / images.numel()


def train_autoencoder(
    images: np.ndarray, cfg: PretrainConfig, desc: str = "autoencoder"
) -> tuple[TiedAutoencoder, dict]:
    """Adam on uint8 (N, C, S, S) images ((N, S, S): gray), a held-out split;
    returns (model, metrics)."""
    if cfg.epochs is None or cfg.batch_size is None or cfg.warmup_steps is None:
        cfg = cfg.resolved()
    gen = torch.Generator().manual_seed(cfg.seed)
    x = torch.from_numpy(images).float().div_(255.0)
    if x.ndim == 3:
        x = x.unsqueeze(1)
    order = torch.randperm(len(x), generator=gen)
    n_val = max(1, int(round(cfg.val_fraction * len(x))))
    val, train = x[order[:n_val]], x[order[n_val:]]
    torch.manual_seed(cfg.seed)
    model = TiedAutoencoder(cfg.model, image_size=x.shape[-1], channels=x.shape[1])
    optim = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    steps = cfg.epochs * math.ceil(len(train) / cfg.batch_size)
    warmup = min(cfg.warmup_steps, steps // 2)

    def schedule(step: int) -> float:  # linear warm-up, then cosine to 5 %
        if step < warmup:
            return (step + 1) / warmup
        t = (step - warmup) / max(steps - warmup, 1)
        return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * t))

    sched = torch.optim.lr_scheduler.LambdaLR(optim, schedule)
    bar = tqdm(range(cfg.epochs), desc=desc, disable=not cfg.progress, unit="epoch")
    start, history = time.perf_counter(), []
    for _ in bar:
        model.train()
        running = 0.0
        for idx in torch.randperm(len(train), generator=gen).split(cfg.batch_size):
            batch = train[idx]
            loss = torch.nn.functional.mse_loss(model(batch), batch)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            sched.step()
            running += float(loss.detach()) * len(idx)
        val_mse = evaluate_mse(model, val)
        history.append({"train_mse": running / len(train), "val_mse": val_mse})
        bar.set_postfix(train=f"{running / len(train):.2e}", val=f"{val_mse:.2e}")
    metrics = {
        "train_mse": evaluate_mse(model, train),
        "val_mse": evaluate_mse(model, val),
        "train_seconds": time.perf_counter() - start,
        "n_train": len(train),
        "n_val": n_val,
        "history": history,
    }
    return model.eval(), metrics


@torch.no_grad()
def background_errors(models, data: dict, spec: GridSpec) -> BackgroundErrors:
    """Each camera's error map |I - A(I)| over its whole database, on the grid."""
    joints = data["joints"]
    n_pan, n_tilt = spec.n_pan, spec.n_tilt
    maps = []
    for model, camera in zip(models, CAMERAS, strict=True):
        images = data[camera]
        errors = []
        for chunk in np.array_split(np.arange(len(images)), max(len(images) // 500, 1)):
            x = torch.from_numpy(images[chunk]).float().div_(255.0)
            errors.append(channel_error(x, model.eval()(x)))
        error = torch.cat(errors).clamp_(0, 1).mul_(255).round_().to(torch.uint8)
        maps.append(error.reshape(n_pan, n_tilt, *error.shape[-2:]).numpy())
    pans = [joints[::n_tilt, c] for c in range(len(CAMERAS))]
    return BackgroundErrors(maps, pans, joints[:n_tilt, 2])


def _pretrain(cfg: PretrainConfig) -> dict:
    cfg = cfg.resolved()
    start = time.perf_counter()
    data, scene = load_or_build_database(
        cfg.grid, cache=cfg.cache, progress=cfg.progress
    )
    data_seconds = time.perf_counter() - start
    folder = checkpoint_dir(scene, cfg.cache, cfg.grid.detector_input)
    folder.mkdir(parents=True, exist_ok=True)
    report = {
        "scene_hash": scene,
        "checkpoint_dir": str(folder),
        "data_seconds": data_seconds,
        "cameras": {},
    }
    models = []
    for camera in CAMERAS:
        model, metrics = train_autoencoder(
            data[camera], cfg, desc=f"autoencoder {camera}"
        )
        models.append(model)
        torch.save(
            {
                "state_dict": model.state_dict(),
                "config": model.config.to_dict(),
                "scene_hash": scene,
                "camera": camera,
                "grid": asdict(cfg.grid),
                "train_mse": metrics["train_mse"],
                "val_mse": metrics["val_mse"],
                "epochs": cfg.epochs,
            },
            folder / f"{camera}.pt",
        )
        report["cameras"][camera] = metrics
    background_errors(models, data, cfg.grid).save(folder)  # the per-pose floor
    report["total_seconds"] = time.perf_counter() - start
    summary = {k: v for k, v in report.items() if k != "cameras"}
    summary["cameras"] = {
        c: {k: v for k, v in m.items() if k != "history"}
        for c, m in report["cameras"].items()
    }
    (folder / "report.json").write_text(json.dumps(report, indent=2))
    return summary


def pretrain(cfg: PretrainConfig | None = None) -> dict:
    """Build (or load) both databases, train both autoencoders, save the checkpoints.

    Returns a summary (scene hash, checkpoint folder, seconds, train/val MSE per
    camera); the full report with the per-epoch history goes to ``report.json``.
    """
    cfg = cfg or PretrainConfig()
    previous = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _pretrain(cfg)
    finally:
        torch.set_num_threads(previous)  # leave the caller's setting as it was


def load_autoencoders(
    scene_hash: str,
    cache: str | os.PathLike | None = None,
    *,
    detector_input: str = "gray",
    map_location: str | torch.device = "cpu",
) -> tuple[TiedAutoencoder, TiedAutoencoder]:
    """The (left, right) pretrained autoencoders of a scene, in eval mode.

    ``detector_input``: 'gray' (the paper's) or 'rgb' (colour). Raises
    FileNotFoundError naming ``python -m fixrl.pretrain [--detector-input rgb]`` when a
    checkpoint is missing, and ValueError when one was made for another scene (stale)
    or for the other input.
    """
    command = pretrain_command(detector_input)
    folder = checkpoint_dir(scene_hash, cache, detector_input)
    root = checkpoint_dir(scene_hash, cache)
    models = []
    for camera in CAMERAS:
        path = folder / f"{camera}.pt"
        if not path.is_file():
            others = sorted(p.name for p in root.parent.glob("*") if p != root)
            stale = (
                f" (checkpoints exist only for other scenes {others}: stale)"
                if others
                else ""
            )
            raise FileNotFoundError(
                f"no pretrained {detector_input} {camera} autoencoder for scene "
                f"{scene_hash} at {path}{stale}; make one with `{command}` (same "
                "--image-size/--gray-size as the env, --out for another cache folder)"
            )
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
        if ckpt.get("scene_hash") != scene_hash:
            raise ValueError(
                f"stale autoencoder checkpoint {path}: made for scene "
                f"{ckpt.get('scene_hash')}, the env's scene is {scene_hash}; rerun "
                f"`{command}`"
            )
        config = AutoencoderConfig(**ckpt["config"])
        if config.channels != CHANNELS[detector_input]:
            raise ValueError(
                f"{path} holds a {config.channels}-channel autoencoder, the "
                f"{detector_input} detector needs {CHANNELS[detector_input]}; make "
                f"the right one with `{command}`"
            )
        model = TiedAutoencoder(config)
        model.load_state_dict(ckpt["state_dict"])
        models.append(model.eval())
    return models[0], models[1]


def load_or_pretrain_autoencoders(
    scene_hash: str,
    image_size: int,
    *,
    detector_input: str = "gray",
    cache: str | Path | None = None,
    ae_grid: int = GRID,
    ae_epochs: int | None = None,
    progress: bool = False,
    scene: SceneConfig | None = None,
) -> tuple[TiedAutoencoder, TiedAutoencoder]:
    """The scene's pretrained (left, right) autoencoders; pretrained first if none
    match (SII-C1a), for the learner and the gymnasium task alike: on the empty
    table of ``scene`` (None: the paper's), whose ``scene_hash`` the caller gives.
    A file lock in the cache makes concurrent envs (vector workers, async
    collectors) pretrain once and the others wait."""
    folder = cache_dir(cache)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "pretrain.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        try:
            return load_autoencoders(scene_hash, cache, detector_input=detector_input)
        except FileNotFoundError as missing:
            warnings.warn(
                f"{missing}\n-> pretraining them now ({ae_grid} x {ae_grid} grid)",
                stacklevel=3,
            )
        grid = GridSpec(
            n_pan=ae_grid,
            n_tilt=ae_grid,
            image_size=image_size,
            detector_input=detector_input,
            scene=scene,
        )
        epochs = {"epochs": ae_epochs} if ae_epochs else {}
        pretrain(PretrainConfig(grid=grid, cache=cache, progress=progress, **epochs))
        return load_autoencoders(scene_hash, cache, detector_input=detector_input)
