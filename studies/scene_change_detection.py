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
from fixrl.experiments.scene_change import recovery
from fixrl.options import (
    NON_EMPTY,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Range,
)
from fixrl.training.adaptation import BackgroundAdaptation, RepretrainedDetectors
from fixrl.training.logs import near_fixation_detection
from fixrl.training.reward_env import build_env, make_gp_filter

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


def arm_config(args: Options, arm: str) -> LearnerConfig:
    """The learner config of one arm: the default weak reward (or ``--learner``'s),
    sync, with the change."""
    argv = []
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
    adaptation = BackgroundAdaptation(cfg, env) if arm == "adaptive" else None
    repretrained = RepretrainedDetectors(cfg, env) if arm == "repretrain" else None
    gp_filter = make_gp_filter(cfg)
    policy = Controller(env, args.gain, args.noise_rad, cfg.max_step_rad, cfg.seed)
    rows, window, step, drift = [], [], 0, {}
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
    return {"config": dataclasses.asdict(cfg), "seconds": seconds, "windows": rows}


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
        print(arm, json.dumps(results[arm]["summary"]))
        study = {"options": dataclasses.asdict(args), "arms": results}
        (args.out / "study.json").write_text(json.dumps(study, indent=1, default=str))
    plot(results, args.change_at, args.out)
    return results


if __name__ == "__main__":
    main()
