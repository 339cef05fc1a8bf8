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
    empty_scene_hash,
    load_or_build_database,
)
from fixrl.pretrain.occluders import MIN_OCCLUDER_SIZE, OCCLUDER_SIZE, occlude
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
    occluders: Annotated[float, Range(0, 1)] = 0.0
    """Share of the training images whose input carries a random occluder while the
    target stays the clean render: a denoising autoencoder that reconstructs the
    empty table through an object (``fixrl.pretrain.occluders``; beyond the paper).
    0: the paper's plain reconstruction loss."""
    occluder_size: Annotated[float, Range(MIN_OCCLUDER_SIZE, 1)] = OCCLUDER_SIZE
    """The largest occluder's diameter, as a share of the image side."""
    threads: PositiveInt = 1
    """torch intra-op threads. 1: on a shared 2-core machine two threads collapse
    when another job holds a core (docs/reward.md)."""
    cache: str | Path | None = None
    """Cache folder (default ``$FIXRL_CACHE`` or ``~/.cache/fixrl``)."""
    progress: bool = True
    """tqdm progress bars."""
    if_missing: bool = False
    """Pretrain only when the scene's autoencoders of this input and these occluders
    are missing from the cache; otherwise keep them (``pretrain`` returns their
    folder with ``"kept": True``)."""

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
    occluders: float = 0.0,
    occluder_size: float = OCCLUDER_SIZE,
) -> Path:
    """Folder of a scene's autoencoders: the gray ones in it, colour ones in its
    ``rgb/`` subfolder, denoising ones (``occluders`` > 0, ``PretrainConfig``) in
    ``<input>-occluders<share>-<size>/``."""
    folder = cache_dir(cache) / "autoencoders" / scene_hash
    gray = check_detector_input(detector_input) == "gray"
    if occluders:
        return folder / f"{detector_input}-occluders{occluders:g}-{occluder_size:g}"
    return folder if gray else folder / "rgb"


def pretrain_command(
    detector_input: str = "gray",
    occluders: float = 0.0,
    occluder_size: float = OCCLUDER_SIZE,
) -> str:
    """The command that makes a scene's autoencoders of that input and training."""
    command = COMMAND if detector_input == "gray" else f"{COMMAND} --detector-input rgb"
    if occluders:
        command += f" --occluders {occluders:g} --occluder-size {occluder_size:g}"
    return command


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
    # the occluders' own stream: the batch order stays that of occluders=0
    occluder_gen = torch.Generator().manual_seed(cfg.seed + 1)
    bar = tqdm(range(cfg.epochs), desc=desc, disable=not cfg.progress, unit="epoch")
    start, history = time.perf_counter(), []
    for _ in bar:
        model.train()
        running = 0.0
        for idx in torch.randperm(len(train), generator=gen).split(cfg.batch_size):
            batch = train[idx]
            inputs = occlude(batch, cfg.occluders, cfg.occluder_size, occluder_gen)
            loss = torch.nn.functional.mse_loss(model(inputs), batch)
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
    folder = checkpoint_dir(
        scene, cfg.cache, cfg.grid.detector_input, cfg.occluders, cfg.occluder_size
    )
    folder.mkdir(parents=True, exist_ok=True)
    report = {
        "scene_hash": scene,
        "checkpoint_dir": str(folder),
        "data_seconds": data_seconds,
        "occluders": cfg.occluders,
        "occluder_size": cfg.occluder_size,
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
                "occluders": cfg.occluders,
                "occluder_size": cfg.occluder_size,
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
    if cfg.if_missing:
        scene = empty_scene_hash(cfg.grid)
        variant = dict(
            detector_input=cfg.grid.detector_input,
            occluders=cfg.occluders,
            occluder_size=cfg.occluder_size,
        )
        try:
            load_autoencoders(scene, cfg.cache, **variant)
        except FileNotFoundError:
            pass
        else:
            folder = checkpoint_dir(scene, cfg.cache, **variant)
            return {"scene_hash": scene, "checkpoint_dir": str(folder), "kept": True}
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
    occluders: float = 0.0,
    occluder_size: float = OCCLUDER_SIZE,
    map_location: str | torch.device = "cpu",
) -> tuple[TiedAutoencoder, TiedAutoencoder]:
    """The (left, right) pretrained autoencoders of a scene, in eval mode.

    ``detector_input``: 'gray' (the paper's) or 'rgb' (colour); ``occluders`` > 0:
    the denoising ones pretrained with that share of occluded inputs. Raises
    FileNotFoundError naming ``python -m fixrl.pretrain [--detector-input rgb]
    [--occluders ...]`` when a checkpoint is missing, and ValueError when one was made
    for another scene (stale), for the other input or with other occluders.
    """
    command = pretrain_command(detector_input, occluders, occluder_size)
    folder = checkpoint_dir(scene_hash, cache, detector_input, occluders, occluder_size)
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
        made = (ckpt.get("occluders", 0.0), ckpt.get("occluder_size", OCCLUDER_SIZE))
        if made[0] != occluders or (occluders and made[1] != occluder_size):
            raise ValueError(
                f"{path} was pretrained with occluders={made[0]:g}, occluder_size="
                f"{made[1]:g}; asked for occluders={occluders:g}, occluder_size="
                f"{occluder_size:g}: make the right one with `{command}`"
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
    occluders: float = 0.0,
    occluder_size: float = OCCLUDER_SIZE,
) -> tuple[TiedAutoencoder, TiedAutoencoder]:
    """The scene's pretrained (left, right) autoencoders; pretrained first if none
    match (SII-C1a), for the learner and the gymnasium task alike: on the empty
    table of ``scene`` (None: the paper's), whose ``scene_hash`` the caller gives;
    ``occluders`` > 0: the denoising ones (``PretrainConfig.occluders``).
    A file lock in the cache makes concurrent envs (vector workers, async
    collectors) pretrain once and the others wait."""
    folder = cache_dir(cache)
    folder.mkdir(parents=True, exist_ok=True)
    variant = dict(
        detector_input=detector_input,
        occluders=occluders,
        occluder_size=occluder_size,
    )
    with open(folder / "pretrain.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        try:
            return load_autoencoders(scene_hash, cache, **variant)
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
        pretrain(
            PretrainConfig(
                grid=grid,
                cache=cache,
                progress=progress,
                occluders=occluders,
                occluder_size=occluder_size,
                **epochs,
            )
        )
        return load_autoencoders(scene_hash, cache, **variant)
