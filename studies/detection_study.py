"""Detection study, gray vs colour: per object, how far the detection lands
from the exact projection of the object's centre, near fixation and while exploring,
for each detector input (gray: the paper's; rgb) and centre estimate (kde: the refined
argmax of eqs. 5-6; blob: the centroid of the blob around it), and whether the error
peak tells a seen object from an empty view (a confidence signal).

    python studies/detection_study.py [--inputs gray rgb] [--centers kde blob] \
        [--placements 30] [--episodes 40] [--empty-views 400] [--seed 0] \
        [--occluders 0 0.5] [--out docs/results/detection]

Needs the pretrained autoencoders of each input (``python -m fixrl.pretrain`` and
``python -m fixrl.pretrain --detector-input rgb``; with ``--occluders``, the
denoising ones too, ``... --occluders 0.5``). Every variant sees the same
renders. Three sets of camera views:

- near fixation: per object of the training and test sets (or of ``--object-set``),
  ``--placements`` random placements with q = oracle + U(-0.05, 0.05) rad per joint,
  both cameras;
- exploration: ``--episodes`` episodes of N_eps uniformly random steps from s_0 (the
  states a learner starts from), objects drawn at random;
- empty table: ``--empty-views`` random joint configurations without an object.

Writes ``study.json`` (every figure below), ``table.md`` (per object), ``fig6.png``
(detection error along the exploration stream, Fig. 6, gray vs colour),
``per_object.png`` and ``confidence.png`` into ``--out``.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from tqdm.auto import tqdm

from fixrl.cli import parse
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.envs import StereoHeadSim
from fixrl.envs.scene_variation import SCENE_FIELDS, SceneConfig
from fixrl.envs.simulator import HeadConfig
from fixrl.experiments.detection_stats import IMPULSE_PX, error_stats
from fixrl.options import NON_EMPTY, NonNegativeInt, PositiveInt
from fixrl.pretrain import load_detector
from fixrl.transforms import AnomalyDetection
from fixrl.transforms.grayscale import small_views

NEAR_RAD = 0.05  # near fixation: oracle joints +- this, per joint
CAMS = ("left", "right")


def make_detectors(
    scene: str, inputs, centers, floors, cache, occluders=(0.0,)
) -> dict[str, AnomalyDetection]:
    """One ``AnomalyDetection`` per (input, centre, floor, occluders), each with its
    own keys; the denoising autoencoders' variants end in ``-occluders<share>``."""
    out = {}
    grid = itertools.product(inputs, centers, floors, occluders)
    for mode, center, floor, share in grid:
        name = f"{mode}-{center}" + ("-floor" if floor == "on" else "")
        name += f"-occluders{share:g}" if share else ""
        out[name] = load_detector(
            scene,
            cache,
            detector_input=mode,
            occluders=share,
            center=center,
            floor=floor == "on",
            out_keys=[("det", name, c) for c in CAMS],
            peak_keys=[("peak", name, c) for c in CAMS],
        )
    return out


class Recorder:
    """Renders a state, runs every detector on it and keeps one row per state."""

    def __init__(self, sim: StereoHeadSim, detectors: dict[str, AnomalyDetection]):
        self.sim, self.detectors = sim, detectors
        self.rows: list[dict] = []
        self.seconds = {name: 0.0 for name in detectors}

    def record(self, **extra) -> None:
        td = small_views(*self.sim.render(), self.sim.joints)
        uv_l, uv_r, seen = self.sim.projections_px()
        row = {"projection": np.stack([uv_l, uv_r]), "in_view": seen, **extra}
        for name, det in self.detectors.items():
            start = time.perf_counter()
            td = det(td)
            self.seconds[name] += time.perf_counter() - start
            row[name] = np.stack(
                [td["det", name, c].numpy() for c in ("left", "right")]
            )
            row[f"{name}/peak"] = np.array([float(td["peak", name, c]) for c in CAMS])
        self.rows.append(row)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack([r[k] for r in self.rows]) for k in self.rows[0]}


def near_fixation(sim, detectors, placements: int, rng) -> dict[str, np.ndarray]:
    rec = Recorder(sim, detectors)
    for k in tqdm(range(len(sim.objects)), desc="near fixation", unit="object"):
        for _ in range(placements):
            sim.place_object(rng, k)
            sim.set_joints(sim.oracle_joints() + rng.uniform(-NEAR_RAD, NEAR_RAD, 3))
            rec.record(object=k, joints=sim.joints.copy())
    return rec.arrays()


def exploration(sim, detectors, episodes: int, rng) -> dict[str, np.ndarray]:
    rec = Recorder(sim, detectors)
    bound = sim.config.max_step_rad
    for _ in tqdm(range(episodes), desc="exploration", unit="episode"):
        sim.place_object(rng)
        sim.set_joints(np.asarray(sim.config.initial_joints))
        for _ in range(sim.config.max_steps + 1):
            rec.record(object=sim.object_index, joints=sim.joints.copy())
            sim.apply_action(rng.uniform(-bound, bound, 3))
    return rec.arrays(), rec.seconds


def empty_views(
    detectors, n: int, rng, scene=None, config: HeadConfig | None = None
) -> dict[str, np.ndarray]:
    sim = StereoHeadSim("train", config, empty_table=True, scene=scene)
    rec = Recorder(sim, detectors)
    for _ in tqdm(range(n), desc="empty table", unit="view"):
        sim.set_joints(rng.uniform(sim.joint_low, sim.joint_high))
        rec.record(object=-1, joints=sim.joints.copy())
    sim.close()
    return rec.arrays()


def errors(data: dict, name: str) -> np.ndarray:
    """(T, 2) detection errors, NaN where that camera does not see the object."""
    err = np.linalg.norm(data[name] - data["projection"], axis=-1)
    return np.where(data["in_view"], err, np.nan)


def summarise(near, explore, empty, names, objects, groups) -> dict:
    """``groups``: name -> (first, end) object indices, e.g. the training and the
    test set."""
    out = {"impulse_threshold_px": IMPULSE_PX, "variants": {}}
    for name in names:
        v = {"near": {}, "explore": {}}
        for split, data in (("near", near), ("explore", explore)):
            err = errors(data, name)
            v[split]["all"] = error_stats(err[np.isfinite(err)])
            for sets, (lo, hi) in groups.items():
                mask = (data["object"] >= lo) & (data["object"] < hi)
                e = err[mask]
                v[split][sets] = error_stats(e[np.isfinite(e)])
            v[split]["per_object"] = {
                obj: error_stats(
                    err[data["object"] == k][np.isfinite(err[data["object"] == k])]
                )
                for k, obj in enumerate(objects)
            }
        v["confidence"] = confidence(explore, empty, name)
        out["variants"][name] = v
    return out


def confidence(explore, empty, name) -> dict:
    """Does the error peak separate views with the object from views without it?"""
    empty_peak = empty[f"{name}/peak"].ravel()
    threshold = float(np.percentile(empty_peak, 99))
    peak = explore[f"{name}/peak"]
    seen = explore["in_view"]
    err = errors(explore, name)
    hit = seen & (err <= IMPULSE_PX)
    miss = seen & (err > IMPULSE_PX)
    seen_p, empty_p = peak[seen], empty_peak
    # AUROC: P(peak of a seen-object view > peak of an empty view)
    auroc = float((seen_p[:, None] > empty_p[None, :]).mean()) if seen_p.size else 0.0
    return {
        "empty_peak_p99": threshold,
        "auroc_seen_vs_empty": auroc,
        "seen_above_threshold": float((peak[seen] > threshold).mean()),
        "out_of_view_below_threshold": float((peak[~seen] <= threshold).mean())
        if (~seen).any()
        else None,
        "impulses_below_threshold": float((peak[miss] <= threshold).mean())
        if miss.any()
        else None,
        "hits_above_threshold": float((peak[hit] > threshold).mean()),
        "n_out_of_view": int((~seen).sum()),
        "n_impulses": int(miss.sum()),
    }


def write_table(summary: dict, objects: list[str], out: Path) -> None:
    names = list(summary["variants"])
    head = "| object | " + " | ".join(names) + " |"
    lines = [
        "Near fixation (oracle +- 0.05 rad): median error px / impulse rate; "
        "exploration below.",
        "",
        head,
        "|---" * (len(names) + 1) + "|",
    ]
    for split in ("near", "explore"):
        if split == "explore":
            lines += ["", "Exploration (random steps from s_0):", "", head]
            lines.append("|---" * (len(names) + 1) + "|")
        for obj in [*objects, "all"]:
            cells = []
            for name in names:
                s = summary["variants"][name][split]
                s = s["all"] if obj == "all" else s["per_object"][obj]
                cells.append(
                    f"{s['median_px']:.2f} / {s['impulse_rate']:.1%}" if s["n"] else "-"
                )
            lines.append(f"| {obj} | " + " | ".join(cells) + " |")
    (out / "table.md").write_text("\n".join(lines) + "\n")


def plot(near, explore, empty, summary, objects, out: Path, window=600) -> None:
    names = list(summary["variants"])
    fig, ax = plt.subplots(figsize=(10, 3.5))
    for name in names:
        e = errors(explore, name)[:window, 0]
        ax.plot(e, lw=0.8, label=name)
    ax.axhline(
        IMPULSE_PX, color="k", ls="--", lw=0.8, label=f"impulse > {IMPULSE_PX:g}"
    )
    ax.set(
        xlabel="state (random exploration, left camera)",
        ylabel="detection error (px, 200x200)",
        yscale="log",
        title="Fig. 6: detection error along a random exploration",
    )
    ax.legend(fontsize=8, ncol=len(names) + 1)
    fig.tight_layout()
    fig.savefig(out / "fig6.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.8 / len(names)
    x = np.arange(len(objects))
    for i, name in enumerate(names):
        per = summary["variants"][name]["near"]["per_object"]
        ax.bar(x + i * width, [per[o]["median_px"] for o in objects], width, label=name)
    ax.axhline(1.5, color="k", ls="--", lw=0.8, label="target 1.5 px")
    ax.set_xticks(x + 0.4 - width / 2, objects, rotation=40, ha="right", fontsize=8)
    ax.set(ylabel="median error near fixation (px)", yscale="log")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "per_object.png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3), sharey=True)
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        seen = explore["in_view"]
        peak = explore[f"{name}/peak"]
        bins = np.linspace(0, max(peak.max(), empty[f"{name}/peak"].max()), 40)
        ax.hist(empty[f"{name}/peak"].ravel(), bins, alpha=0.6, label="empty table")
        ax.hist(peak[seen], bins, alpha=0.6, label="object in view")
        ax.hist(peak[~seen], bins, alpha=0.6, label="object out of view")
        ax.set(title=name, xlabel="peak error", yscale="log")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "confidence.png", dpi=120)
    plt.close(fig)


@dataclasses.dataclass(frozen=True)
class Options(SceneConfig):
    """The command line of ``studies/detection_study.py``; the scene's options
    (``SceneConfig``, default the paper's scene) set the table every view shows, e.g.
    ``--distractors 4`` (its autoencoders pretrained on that scene:
    ``python -m fixrl.pretrain --detector-input rgb --distractors 4``)."""

    inputs: Annotated[tuple[str, ...], NON_EMPTY] = ("gray", "rgb")
    """Detector inputs compared: 'gray', 'rgb'."""
    centers: Annotated[tuple[str, ...], NON_EMPTY] = ("kde", "blob")
    """Centre estimates compared: 'kde', 'blob'."""
    floors: Annotated[tuple[str, ...], NON_EMPTY] = ("off", "on")
    """Background floor off/on."""
    placements: PositiveInt = 30
    """Near-fixation placements per object (x2 cams)."""
    episodes: PositiveInt = 40
    """Episodes of random exploration."""
    empty_views: PositiveInt = 400
    """Random views of the empty table."""
    seed: NonNegativeInt = 0
    """Seed of the placements, views and moves."""
    object_set: str = "all"
    """The objects placed: 'all' (the training and the test set, reported
    apart), or one set: 'train', 'test', 'eval' (evaluation only) or an object-set
    JSON file (``fixrl.envs.objects``)."""
    occluders: Annotated[tuple[float, ...], NON_EMPTY] = (0.0,)
    """The autoencoders compared, by the share of occluded inputs they were
    pretrained with: 0 the paper's, above 0 the denoising ones (``python -m
    fixrl.pretrain --occluders``)."""
    cache: str | None = None
    """fixrl cache with the autoencoders (None: $FIXRL_CACHE or ~/.cache/fixrl)."""
    image_size: PositiveInt = FULL_IMAGE_SIZE
    """Side of the rendered camera frames (200: the paper's). The detector reads
    50 x 50 images either way and its detections are in the 200 x 200 frame; the
    render size is part of the scene's hash, so it reads autoencoders pretrained at
    that size (``python -m fixrl.pretrain --image-size``)."""
    out: str = "docs/results/detection"
    """Folder of study.json, table.md and the figures."""


def main() -> None:
    a = parse(Options, description=__doc__)
    torch.set_num_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = SceneConfig(**{name: getattr(a, name) for name in SCENE_FIELDS})
    head = HeadConfig(image_size=a.image_size)
    sim = StereoHeadSim(a.object_set, head, scene=scene)
    detectors = make_detectors(
        sim.scene_hash(), a.inputs, a.centers, a.floors, a.cache, a.occluders
    )
    rng = np.random.default_rng(a.seed)
    near = near_fixation(sim, detectors, a.placements, rng)
    explore, seconds = exploration(sim, detectors, a.episodes, rng)
    empty = empty_views(detectors, a.empty_views, rng, scene, head)
    objects = [o.name for o in sim.objects]
    if a.object_set == "all":
        n_train = len(StereoHeadSim("train").objects)
        groups = {"train": (0, n_train), "test": (n_train, len(objects))}
    else:
        groups = {Path(a.object_set).stem: (0, len(objects))}
    summary = summarise(near, explore, empty, list(detectors), objects, groups)
    n_states = len(explore["object"])
    for name, s in seconds.items():  # both cameras' detection per state
        summary["variants"][name]["detect_ms_per_step"] = 1e3 * s / n_states
    summary["config"] = dataclasses.asdict(a)
    summary["objects"] = objects
    (out / "study.json").write_text(json.dumps(summary, indent=2))
    write_table(summary, objects, out)
    plot(near, explore, empty, summary, objects, out)
    for name, v in summary["variants"].items():
        print(
            f"{name}: near median {v['near']['all']['median_px']:.2f} px "
            f"impulses {v['near']['all']['impulse_rate']:.1%}; explore median "
            f"{v['explore']['all']['median_px']:.2f} px impulses "
            f"{v['explore']['all']['impulse_rate']:.1%}; AUROC "
            f"{v['confidence']['auroc_seen_vs_empty']:.3f}"
        )
    sim.close()


if __name__ == "__main__":
    main()
