"""The detector through a change of scene, without a learner: frozen, adaptive and
re-pretrained autoencoders side by side, on the same frames.

    python studies/scene_change_detection.py \
        --change light_intensity=0.6 light_elevation_deg=30 --change-at 5000 \
        --steps 20000 --out docs/results/changing_scene/light_detection

A learner's frames, cheaply: the training env of the default weak reward (the
colour detector, its background floor, the GP filter of Algorithm 1) is driven by a
noisy proportional controller towards the exact fixation (``--gain`` of the
remaining joint error per step, plus Gaussian noise of ``--noise-rad``), so that
most frames are near fixation and each episode starts from a new placement, as in
training. At env step ``--change-at`` the scene changes (``--change``, SceneConfig
fields). Each arm sees the same placements:

- ``frozen``: the paper's autoencoders, pretrained on the starting scene;
- ``adaptive``: ``--adapt-background`` (``fixrl.training.adaptation``), with the
  floor following at ``--floor-rate``;
- ``repretrain``: at the change, the autoencoders and floor pretrained on the new
  empty scene (the upper bound; pretrained first when none are cached).

Per window of ``--window`` steps: the detection median and impulse rate near
fixation (``fixrl.training.logs.near_fixation_detection``), the GP filter's drop
rate and the drift. ``study.json`` holds them and each arm's summary (the level
before the change, the first window from which the median stays within ``--bound``
of it, the level at the end); ``detection.png`` draws them with the change marked.

``--impulse-frames N`` looks at the impulses after the change: per episode and
camera, how many of its frames near fixation were impulses (an episode of which
90 % or more were is *locked* on something that is not the target), and up to N
impulse frames of the second half of the steps after the change (the lasting
ones) drawn in ``impulses_<arm>.png`` (the detector's image, its
autoencoders' error, the background floor at that pose, the error above the floor;
red: the detection, green: the truth).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
from tensordict import TensorDictBase
from tqdm import tqdm

from fixrl import keys
from fixrl.cli import parse, usage_error
from fixrl.config.learner import (
    LearnerConfig,
    parse_learner_args,
    seed_everything,
    validate,
)
from fixrl.constants import DETECTION_IMPULSE_PX, FULL_IMAGE_SIZE
from fixrl.experiments.scene_change import recovery
from fixrl.options import (
    NON_EMPTY,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Range,
)
from fixrl.training.adaptation import (
    IMAGES,
    BackgroundAdaptation,
    RepretrainedDetectors,
)
from fixrl.training.logs import (
    DETECTION_VIEWS,
    detection_errors,
    near_fixation_detection,
)
from fixrl.training.reward_env import build_env, detection_of, make_gp_filter

RAW_ERROR_KEYS = (keys.RAW_ERROR_MAP_LEFT, keys.RAW_ERROR_MAP_RIGHT)
Arm = Literal["frozen", "adaptive", "repretrain"]
ARMS: tuple[Arm, ...] = ("frozen", "adaptive", "repretrain")


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/scene_change_detection.py``."""

    change: Annotated[tuple[str, ...], NON_EMPTY] = (
        "light_intensity=0.6",
        "light_elevation_deg=30",
    )
    """The scene change, as SceneConfig field=value words."""
    scene: tuple[str, ...] = ()
    """The starting scene (field=value words; none: the paper's)."""
    change_at: PositiveInt = 5000
    """Env step of the change."""
    steps: PositiveInt = 20000
    """Env steps per arm."""
    arms: Annotated[tuple[Arm, ...], NON_EMPTY] = ARMS
    """Which arms to run (frozen, adaptive, repretrain)."""
    window: PositiveInt = 500
    """Steps per point of the curves."""
    bound: PositiveFloat = 1.5
    """Recovered: the window median within this factor of the level before."""
    gain: PositiveFloat = 0.5
    """Fraction of the remaining joint error the controller moves per step."""
    noise_rad: NonNegativeFloat = 0.01
    """Std of the controller's Gaussian noise per joint (rad)."""
    floor_rate: Annotated[float, Range(0, 1)] = 0.05
    """The adaptive arm's --adapt-floor-rate."""
    adapt_every: PositiveInt = 500
    """The adaptive arm's --adapt-every."""
    adapt_updates: NonNegativeInt = 1
    """The adaptive arm's --adapt-updates."""
    adapt_lr: PositiveFloat = 1e-4
    """The adaptive arm's --adapt-lr."""
    seed: NonNegativeInt = 0
    """Seed of the env (placements) and the controller's noise."""
    out: Path = Path("docs/results/changing_scene/light_detection")
    """Folder of study.json and detection.png."""
    learner: tuple[str, ...] = ()
    """Other learner options, as KEY=VALUE words (e.g. detector_input=gray, or
    preset=tiny)."""
    impulse_frames: NonNegativeInt = 0
    """Impulse frames near fixation to draw per arm, from the second half of the
    steps after the change (0: none; the per-episode impulse counts after the
    change are kept whenever this is above 0)."""


def arm_config(args: Options, arm: str) -> LearnerConfig:
    """The learner config of one arm: the default weak reward (or ``--learner``'s),
    sync, with the change."""
    # the arm's own settings first, so that an option that needs them (e.g.
    # adapt_hold, which needs the adaptive background) validates
    argv = ["--collector", "sync"]
    argv += ["--adapt-background", "true"] if arm == "adaptive" else []
    for word in args.learner:
        key, sep, value = word.partition("=")
        if not sep:
            usage_error(Options, f"--learner {word!r} must be KEY=VALUE")
        argv += [f"--{key.replace('_', '-')}", value]
    cfg = dataclasses.replace(
        parse_learner_args(argv),
        collector="sync",
        seed=args.seed,
        progress=False,
        scene=args.scene,
        scene_changes=tuple(f"{args.change_at}:{w}" for w in args.change),
        adapt_background=arm == "adaptive",
        adapt_every=args.adapt_every,
        adapt_updates=args.adapt_updates,
        adapt_lr=args.adapt_lr,
        adapt_floor_rate=args.floor_rate if arm == "adaptive" else 0.0,
        repretrain_on_change=arm == "repretrain",
    )
    validate(cfg)
    return cfg


class Controller:
    """A noisy proportional controller towards the exact fixation (the study's
    stand-in for a learner: it needs the simulator's truth, which the learner never
    reads)."""

    def __init__(self, env, gain: float, noise_rad: float, max_step: float, seed):
        self.env, self.gain, self.noise, self.max_step = env, gain, noise_rad, max_step
        self.rng = np.random.default_rng(seed)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        q = td.get(keys.JOINTS).numpy()
        target = self.env.base_env.oracle_joints()
        step = self.gain * (target - q) + self.rng.normal(0, self.noise, 3)
        step = np.clip(step, -self.max_step, self.max_step).astype(np.float32)
        td.set(keys.ACTION, torch.as_tensor(step))
        return td


def run_arm(args: Options, arm: str) -> dict:
    cfg = arm_config(args, arm)
    torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)
    env = build_env(cfg, object_set="train", seed=cfg.seed, training=True)
    gp_filter = make_gp_filter(cfg)
    adaptation = (
        BackgroundAdaptation(cfg, env, gp_filter) if arm == "adaptive" else None
    )
    repretrained = RepretrainedDetectors(cfg, env) if arm == "repretrain" else None
    policy = Controller(env, args.gain, args.noise_rad, cfg.max_step_rad, cfg.seed)
    rows, window, step, drift = [], [], 0, {}
    episodes, frames_drawn = [], []  # --impulse-frames
    draw_from = args.change_at + (args.steps - args.change_at) // 2  # lasting ones
    start = time.time()
    bar = tqdm(total=args.steps, desc=arm, dynamic_ncols=True)
    while step < args.steps:
        episode = env.rollout(cfg.episode_steps, policy, break_when_any_done=True)
        # the training loop's cadence: batches of frames_per_batch steps
        batches = episode.split(cfg.frames_per_batch)
        for batch in batches:
            if repretrained is not None:
                repretrained.show(int(batch.get(("next", *keys.SCENE_VERSION)).max()))
            if adaptation is not None:
                drift.update(adaptation(batch))
            gp_filter(batch)
            if gp_filter.fit_due:
                gp_filter.fit()
        n = episode.numel()
        if args.impulse_frames and step >= args.change_at:
            background = detection_of(env).background
            episodes += episode_impulses(
                episode,
                step,
                background,
                IMAGES[cfg.detector_input],
                frames_drawn,
                args.impulse_frames if step >= draw_from else 0,
            )
        window += batches
        step += n
        bar.update(n)
        frames_in = sum(b.numel() for b in window)
        last = step >= args.steps and 2 * frames_in >= args.window  # not a sliver
        if frames_in >= args.window or last:
            frames = torch.cat([b.reshape(-1) for b in window])
            rows.append(window_row(frames, step, gp_filter, drift))
            window = []
    bar.close()
    if adaptation is not None:
        adaptation.close()
    env.close()
    seconds = time.time() - start
    out = {"config": dataclasses.asdict(cfg), "seconds": seconds, "windows": rows}
    if args.impulse_frames:
        out["episodes"] = episodes
        draw_impulse_frames(frames_drawn, args.out / f"impulses_{arm}.png")
    return out


def episode_impulses(episode, step, background, image_keys, drawn, limit) -> list[dict]:
    """Per camera, the episode's frames near fixation and its impulses among them;
    appends up to ``limit`` impulse frames in all to ``drawn`` (two per episode and
    camera at most, so that they come from several episodes)."""
    nxt = episode.get("next")
    rows = []
    for c, (detection_key, projection_key, _) in enumerate(DETECTION_VIEWS):
        error, _, near = detection_errors(nxt, c)
        impulse = near & (error > DETECTION_IMPULSE_PX)
        detection = nxt.get(detection_key).reshape(-1, 2).float()
        projection = nxt.get(projection_key).reshape(-1, 2).float()
        rows.append(
            {
                "step": step,
                "camera": c,
                "near": int(near.sum()),
                "impulses": int(impulse.sum()),
            }
        )
        for t in impulse.nonzero().flatten().tolist()[:2]:
            if len(drawn) >= limit:
                break
            q = nxt.get(keys.JOINTS).reshape(-1, 3)[t]
            floor = background.floor(c, q[c : c + 1], q[2:3])[0] if background else None
            drawn.append(
                {
                    "image": nxt.get(image_keys[c]).reshape(
                        -1, *nxt.get(image_keys[c]).shape[-3:]
                    )[t],
                    "error": nxt.get(RAW_ERROR_KEYS[c]).reshape(
                        -1, *nxt.get(RAW_ERROR_KEYS[c]).shape[-2:]
                    )[t],
                    "floor": floor,
                    "detection": detection[t].tolist(),
                    "truth": projection[t].tolist(),
                    "step": step + t,
                    "camera": c,
                }
            )
    return rows


def locked_share(episodes: list[dict], lock: float = 0.9) -> dict:
    """The share of near-fixation frames that were impulses, and of episodes
    (per camera, with frames near fixation) whose frames near fixation were
    ``lock`` or more impulses."""
    near = [e for e in episodes if e["near"]]
    if not near:
        return {}
    frames = sum(e["near"] for e in near)
    return {
        "impulses": sum(e["impulses"] for e in near) / frames,
        "locked_episodes": sum(e["impulses"] >= lock * e["near"] for e in near)
        / len(near),
        "episodes": len(near),
    }


def draw_impulse_frames(drawn: list[dict], path: Path) -> None:
    """One row per impulse frame: image, error, floor, error above the floor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not drawn:
        return
    titles = ("detector image", "autoencoder error", "floor", "error above floor")
    fig, axes = plt.subplots(
        len(drawn), 4, figsize=(8, 2.1 * len(drawn)), squeeze=False
    )
    for row, frame in zip(axes, drawn, strict=True):
        error = frame["error"].float()
        floor = frame["floor"]
        above = (error - floor.float()).clamp(min=0) if floor is not None else error
        image = frame["image"].float()
        image = image / 255.0 if image.max() > 1.0 else image
        panels = (image.permute(1, 2, 0).squeeze(-1), error, floor, above)
        size = error.shape[-1]
        for ax, panel, title in zip(row, panels, titles, strict=True):
            ax.set_xticks([])
            ax.set_yticks([])
            if panel is None:
                continue
            ax.imshow(
                panel.numpy(),
                cmap=None if panel.ndim == 3 else "gray",
                vmin=0,
                vmax=float(error.max()) if panel.ndim == 2 else 1,
            )
            for (u, v), colour in (
                (frame["detection"], "red"),
                (frame["truth"], "lime"),
            ):
                scale = size / FULL_IMAGE_SIZE
                ax.add_patch(
                    plt.Circle(
                        (u * scale - 0.5, v * scale - 0.5),
                        1.5,
                        fill=False,
                        color=colour,
                        lw=1,
                    )
                )
            if frame is drawn[0]:
                ax.set_title(title, fontsize=8)
        row[0].set_ylabel(f"step {frame['step']}\ncam {frame['camera']}", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def window_row(frames: TensorDictBase, step: int, gp_filter, drift: dict) -> dict:
    nxt = frames.get("next")
    row = {"step": step, **near_fixation_detection(nxt)}
    if gp_filter.fitted:  # the drop rate once the GP decides (Algorithm 1, line 3)
        row["dropped"] = 1.0 - float(nxt.get(keys.INLIER).float().mean())
    row.update({k: v for k, v in drift.items() if k.startswith("background_drift")})
    return row


def summarise(windows: list[dict], change_at: int, bound: float) -> dict:
    """The detector's recovery (``fixrl.experiments.scene_change.recovery``) and the
    GP filter's mean drop rate after the change."""
    key = "detection_near_px"
    points = [(w["step"], w[key]) for w in windows if key in w]
    dropped = [
        w["dropped"] for w in windows if w["step"] > change_at and "dropped" in w
    ]
    return {
        **recovery(points, change_at, bound),
        "dropped_after": float(np.mean(dropped)) if dropped else None,
    }


def summarise_impulses(episodes: list[dict], change_at: int) -> dict:
    """``locked_share`` over the first and the second half of the steps after the
    change."""
    if not episodes:
        return {}
    end = max(e["step"] for e in episodes)
    middle = change_at + (end - change_at) / 2
    return {
        "impulses_after_first_half": locked_share(
            [e for e in episodes if e["step"] < middle]
        ),
        "impulses_after_second_half": locked_share(
            [e for e in episodes if e["step"] >= middle]
        ),
    }


def plot(results: dict, change_at: int, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    curves = ("detection_near_px", "detection_near_impulses", "dropped")
    scales = (1.0, 100.0, 100.0)
    for arm, result in results.items():
        for ax, key, scale in zip(axes, curves, scales, strict=True):
            points = [
                (r["step"], scale * r[key]) for r in result["windows"] if key in r
            ]
            if points:
                ax.plot(*zip(*points, strict=True), label=arm)
    for ax, label in zip(
        axes,
        (
            "detection median near fixation (px)",
            "impulses near fixation (%)",
            "GP filter drop rate (%)",
        ),
        strict=True,
    ):
        ax.axvline(change_at, color="k", ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[0].set_yscale("log")
    axes[-1].set_xlabel("env step (the scene changes at the dashed line)")
    fig.tight_layout()
    fig.savefig(out / "detection.png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    args = parse(Options, argv, description=__doc__.split("\n\n")[0])
    if args.change_at >= args.steps:
        usage_error(
            Options,
            f"--change-at {args.change_at} must come before --steps {args.steps}",
        )
    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for arm in args.arms:
        results[arm] = run_arm(args, arm)
        results[arm]["summary"] = summarise(
            results[arm]["windows"], args.change_at, args.bound
        )
        results[arm]["summary"].update(
            summarise_impulses(results[arm].get("episodes", []), args.change_at)
        )
        print(arm, json.dumps(results[arm]["summary"]))
        study = {"options": dataclasses.asdict(args), "arms": results}
        (args.out / "study.json").write_text(json.dumps(study, indent=1, default=str))
    plot(results, args.change_at, args.out)
    return results


if __name__ == "__main__":
    main()
