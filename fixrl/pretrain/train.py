"""Train one ``TiedAutoencoder`` per camera on its database with Adam (SII-C1a).

Checkpoints go to ``cache_dir()/autoencoders/<scene_hash>/<camera>.pt`` with the
state_dict, the model config, the scene hash, the grid and the train/val MSE.
``load_autoencoders`` refuses missing or stale ones with the command that makes them.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from fixrl.models.autoencoder import AutoencoderConfig, TiedAutoencoder
from fixrl.pretrain.data import CAMERAS, GridSpec, cache_dir, load_or_build_database

COMMAND = "python -m fixrl.pretrain"


@dataclass(frozen=True)
class PretrainConfig:
    """Settings of ``python -m fixrl.pretrain``."""

    grid: GridSpec = field(default_factory=GridSpec)
    """The per-camera (pan, tilt) grid and image sizes of the databases."""
    model: AutoencoderConfig = field(default_factory=AutoencoderConfig)
    """Autoencoder sizes (``image_size`` is forced to ``grid.gray_size``)."""
    epochs: int = 40
    """Passes over the training split."""
    batch_size: int = 32
    """Images per Adam step."""
    lr: float = 3e-3
    """Adam learning rate, cosine-annealed to 5 % of it."""
    val_fraction: float = 0.1
    """Held-out share of each database (random views, not a grid block)."""
    seed: int = 0
    """Seeds the split, the initialisation and the batch order."""
    threads: int = 1
    """torch intra-op threads. 1: on the shared 2-core machine, 2 threads collapsed to
    72 s an epoch while another job held a core (1 thread: about 6 s)."""
    cache: str | None = None
    """Cache folder (default ``$FIXRL_CACHE`` or ``~/.cache/fixrl``)."""
    progress: bool = True
    """tqdm progress bars."""


def checkpoint_dir(scene_hash: str, cache: str | os.PathLike | None = None) -> Path:
    return cache_dir(cache) / "autoencoders" / scene_hash


@torch.no_grad()
def evaluate_mse(
    model: TiedAutoencoder, images: torch.Tensor, batch: int = 1000
) -> float:
    """Mean squared reconstruction error over (N, 1, S, S) images."""
    model.eval()
    total = sum(float(((model(x) - x) ** 2).sum()) for x in images.split(batch))
    return total / images.numel()


def train_autoencoder(
    images: np.ndarray, cfg: PretrainConfig, desc: str = "autoencoder"
) -> tuple[TiedAutoencoder, dict]:
    """Adam on uint8 (N, S, S) images, a held-out split; returns (model, metrics)."""
    gen = torch.Generator().manual_seed(cfg.seed)
    x = torch.from_numpy(images).float().div_(255.0).unsqueeze(1)
    order = torch.randperm(len(x), generator=gen)
    n_val = max(1, int(round(cfg.val_fraction * len(x))))
    val, train = x[order[:n_val]], x[order[n_val:]]
    torch.manual_seed(cfg.seed)
    model = TiedAutoencoder(cfg.model, image_size=images.shape[-1])
    optim = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    steps = cfg.epochs * math.ceil(len(train) / cfg.batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        optim, steps, eta_min=0.05 * cfg.lr
    )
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


def _pretrain(cfg: PretrainConfig) -> dict:
    start = time.perf_counter()
    data, scene = load_or_build_database(
        cfg.grid, cache=cfg.cache, progress=cfg.progress
    )
    data_seconds = time.perf_counter() - start
    folder = checkpoint_dir(scene, cfg.cache)
    folder.mkdir(parents=True, exist_ok=True)
    report = {
        "scene_hash": scene,
        "checkpoint_dir": str(folder),
        "data_seconds": data_seconds,
        "cameras": {},
    }
    for camera in CAMERAS:
        model, metrics = train_autoencoder(
            data[camera], cfg, desc=f"autoencoder {camera}"
        )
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
    map_location: str | torch.device = "cpu",
) -> tuple[TiedAutoencoder, TiedAutoencoder]:
    """The (left, right) pretrained autoencoders of a scene, in eval mode.

    Raises FileNotFoundError naming ``python -m fixrl.pretrain`` when a checkpoint is
    missing, and ValueError when one was made for another scene (stale).
    """
    folder = checkpoint_dir(scene_hash, cache)
    models = []
    for camera in CAMERAS:
        path = folder / f"{camera}.pt"
        if not path.is_file():
            others = sorted(p.name for p in folder.parent.glob("*") if p != folder)
            stale = (
                f" (checkpoints exist only for other scenes {others}: stale)"
                if others
                else ""
            )
            raise FileNotFoundError(
                f"no pretrained {camera} autoencoder for scene {scene_hash} at {path}"
                f"{stale}; make one with `{COMMAND}` (same --image-size/--gray-size as "
                "the env, --out for another cache folder)"
            )
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
        if ckpt.get("scene_hash") != scene_hash:
            raise ValueError(
                f"stale autoencoder checkpoint {path}: made for scene "
                f"{ckpt.get('scene_hash')}, the env's scene is {scene_hash}; rerun "
                f"`{COMMAND}`"
            )
        model = TiedAutoencoder(AutoencoderConfig(**ckpt["config"]))
        model.load_state_dict(ckpt["state_dict"])
        models.append(model.eval())
    return models[0], models[1]
