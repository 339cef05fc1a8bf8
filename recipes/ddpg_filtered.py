"""Algorithm 1 (training) + Algorithm 2 (test): DDPG learns binocular fixations.

    python recipes/ddpg_filtered.py                      # the paper's run (filtered)
    python recipes/ddpg_filtered.py --preset quick       # ~10 min demo on 2 CPU cores
    python recipes/ddpg_filtered.py --reward supervised  # eqs. 9-10 instead
    python recipes/ddpg_filtered.py --run-dir runs/x --resume
    python recipes/ddpg_filtered.py --eval-only --checkpoint runs/x/checkpoint

Assembled from TorchRL: the env and its reward/filter transforms in one ``Compose``, a
``Collector``, the filtered ``TensorDictReplayBuffer``, ``DDPGLoss`` (target for Q
only), a hard target update, ``AdditiveGaussianModule`` exploration, offline wandb and
CSV loggers. Everything a run writes lands in its run folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

# this recipe's pieces: recipes/ddpg_parts.py (env, agent), recipes/ddpg_loop.py
from ddpg_loop import collect_and_learn, evaluate_and_report  # noqa: E402
from ddpg_parts import Agent, TrainEnvMaker, autoencoders_of, build_env  # noqa: E402

from fixrl.models.actor_critic import BATCH_NORM_CHOICES  # noqa: E402
from fixrl.training.config import (  # noqa: E402
    add_dataclass_arguments,
    build_config,
    save_config,
)
from fixrl.training.logs import Logs  # noqa: E402
from fixrl.transforms.anomaly import CENTERS  # noqa: E402
from fixrl.transforms.grayscale import DETECTOR_INPUTS  # noqa: E402


@dataclass
class Config:
    """Options of the fixation learner; defaults: the paper's (Table I) or noted."""

    reward: str = "filtered"
    """Reward case: 'filtered' (weak reward + GP filter), 'noisy' (weak, unfiltered) or
    'supervised' (eqs. 9-10 from the true projection)."""
    total_steps: int = 150_000
    """N_tot: training iterations = env steps, one DDPG update each (Table I)."""
    episode_steps: int = 35
    """N_eps: steps per episode (Table I)."""
    batch_size: int = 16
    """N_b: transitions per DDPG update (Table I)."""
    exploration_std: float = 0.02
    """Std of the constant zero-mean Gaussian exploration noise, in radians per joint
    step; the paper's epsilon = 0.02 has no unit (see docs/learner.md)."""
    max_step_rad: float = 0.1
    """Bound of each action component |Delta J_i| (rad)."""
    gamma: float = 0.5
    """Discount factor (not given in the paper; 0.5 learnt faster than 0.9 in the
    quick supervised comparison of docs/learner.md)."""
    target_update_every: int = 100
    """K: the target Q_T copies Q_phi every K updates (not given in the paper)."""
    critic_lr: float = 1e-3
    """Adam learning rate of Q_phi."""
    actor_lr: float = 1e-4
    """Learning rate of pi_theta (hand-tuned in the paper)."""
    actor_optimizer: str = "adam"
    """Optimizer of pi_theta: 'adam' or 'sgd'."""
    buffer_size: int = 100_000
    """Capacity of the circular transition buffer T_buf."""
    learning_starts: int = 500
    """Updates start once the buffer holds this many transitions."""
    frames_per_batch: int = 5
    """Env steps collected between two rounds of updates (as many updates as steps)."""
    n_gp: int = 1000
    """N_gp: transitions seen before the GP filter is fitted (Algorithm 1, line 16)."""
    detector_input: str = "rgb"
    """What the anomaly detector reads: 'rgb' (50 x 50 colour, beyond the paper: sees
    objects whose luminance matches the table's) or 'gray' (50 x 50 gray, the paper's
    SII-C1a); docs/reward.md. The policy reads gray images either way."""
    detector_center: str = "blob"
    """The detection P_O: 'blob' (the error-weighted centroid of the blob around the
    KDE argmax: the object's centre also where its surface is not, e.g. a torus) or
    'kde' (the refined argmax of eqs. 5-6)."""
    detector_floor: bool = True
    """Beyond the paper: detect on the error above the empty scene's own error at
    the camera's pose (``BackgroundErrors``), which removes the table edges, legs and
    floor squares the autoencoder never reconstructs well. False: the paper's E."""
    filter_threshold_px: float = 10.0
    """th: removal threshold on |Delta Det - f(||Delta q||)| in 200x200 pixels."""
    filter_per_camera: bool = True
    """Regress each camera's Delta Det on the norm of *its own* joints' step (pan, tilt)
    instead of the whole ||Delta q||: the other camera's pan does not move it (beyond
    the paper; docs/filter.md). False: the paper's literal input."""
    vergence_penalty: bool = True
    """Add the vergence penalty term (SIII-C, first trick)."""
    image_size: int = 200
    """Camera image side (200 in the paper; small for tests)."""
    eval_episodes: int = 2000
    """Algorithm 2's N_tot test episodes, on each object set."""
    video_episodes: int = 3
    """Evaluation episodes rendered into evaluation.gif (0: none)."""
    checkpoint_every: int = 10_500
    """Steps between checkpoints (a multiple of episode_steps and frames_per_batch)."""
    log_every: int = 175
    """Steps between metric log lines."""
    seed: int = 0
    """Seed of Python, NumPy, torch and the envs."""
    device: str = "cpu"
    """Torch device of the learner ('cpu' or 'cuda')."""
    threads: int = 1
    """torch intra-op threads (1: two threads collapse when the other core is busy)."""
    batch_norm: str = "none"
    """BatchNorm (SIII-B) in the actor and critic: 'all' (after each convolution and
    the heads' first layer: the paper's), 'head' (the heads' first layer only) or
    'none' (default: at N_b = 16 its train/eval mismatch moved the greedy policy's
    fixed point by ~8 px, docs/learner.md)."""
    shared_trunk: bool = True
    """Beyond the paper: pi reads Q's convolutional trunk (its features with the
    gradient stopped) instead of training its own from dQ/da alone (docs/learner.md);
    False: two trunks, as in Fig. 3."""
    collector: str = "async"
    """'async': TorchRL's AsyncCollector steps the env and its reward transforms in a
    worker process while this one learns (on 2 cores the env's cost hides behind the
    updates); 'sync': one process, env step then updates, bitwise reproducible."""
    run_dir: str = ""
    """Run folder; default runs/ddpg_<reward>_s<seed>."""
    resume: bool = False
    """Continue the run in run_dir from its last checkpoint, to the same final step."""
    eval_only: bool = False
    """Only evaluate the policy of --checkpoint (Algorithm 2)."""
    checkpoint: str = ""
    """Checkpoint folder for --eval-only."""
    wandb: bool = True
    """Write offline wandb logs into the run folder."""
    progress: bool = True
    """Show tqdm progress bars."""
    ae_grid: int = 100
    """Pretraining grid side per camera when autoencoders must be trained first."""
    ae_epochs: int = 0
    """Autoencoder epochs when they must be trained first (0: pretraining default)."""
    stop_after: int = 0
    """Stop after the checkpoint at this step, as if killed (tests resume; 0: off)."""
    filter_trim: int = 0
    """Beyond the paper: GP fit -> drop flagged -> refit, this many times (0: off)."""
    gp_likelihood: str = "student_t"
    """GP fit likelihood: 'student_t' (robust to the impulses in the N_gp training
    transitions; beyond the paper, see docs/filter.md) or 'gaussian' (the paper)."""
    critic_loss: str = "l2"
    """Critic loss of DDPGLoss: 'l2' (the paper), 'l1' or 'smooth_l1' (Huber)."""
    reward_median_window: int = 0
    """Beyond the paper: median of each camera's reward term over the last k steps of
    the episode (after ref. [11]; 0: off, else k >= 2)."""


PRESETS = {
    "quick": {
        "total_steps": 12_250,
        "eval_episodes": 100,
        "checkpoint_every": 3500,
        "video_episodes": 2,
    },
    "tiny": {
        "total_steps": 350,
        "eval_episodes": 4,
        "checkpoint_every": 175,
        "image_size": 48,
        "learning_starts": 32,
        "n_gp": 100,
        "video_episodes": 1,
        "log_every": 35,
        "buffer_size": 2000,
        "ae_grid": 8,
        "ae_epochs": 2,
        "collector": "sync",  # bitwise reproducible, also across a resume
    },
}


def fingerprint(cfg: Config) -> str:
    """Hash of the options that must not change across a resume."""
    volatile = {
        "resume",
        "eval_only",
        "checkpoint",
        "progress",
        "device",
        "threads",
        "eval_episodes",
        "video_episodes",
        "wandb",
        "stop_after",
        "collector",
    }
    stable = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in volatile}
    return hashlib.sha256(json.dumps(stable, sort_keys=True).encode()).hexdigest()[:16]


def validate(cfg: Config) -> None:
    if cfg.reward not in ("filtered", "noisy", "supervised"):
        raise ValueError(
            f"reward must be 'filtered', 'noisy' or 'supervised', got {cfg.reward!r}"
        )
    period = np.lcm(cfg.episode_steps, cfg.frames_per_batch)
    if cfg.checkpoint_every % period:
        raise ValueError(
            f"checkpoint_every={cfg.checkpoint_every} must be a multiple of "
            f"{period} (episode_steps and frames_per_batch) so that checkpoints "
            "fall on episode boundaries"
        )
    if cfg.batch_size < 2:
        raise ValueError(f"batch_size must be >= 2 (batch norm), got {cfg.batch_size}")
    if cfg.gp_likelihood not in ("gaussian", "student_t"):
        raise ValueError(
            f"gp_likelihood must be 'gaussian' or 'student_t', got "
            f"{cfg.gp_likelihood!r}"
        )
    if cfg.critic_loss not in ("l2", "l1", "smooth_l1"):
        raise ValueError(
            f"critic_loss must be 'l2', 'l1' or 'smooth_l1', got {cfg.critic_loss!r}"
        )
    if (
        cfg.reward_median_window == 1
        or cfg.reward_median_window < 0
        or cfg.filter_trim < 0
    ):
        raise ValueError(
            f"reward_median_window must be 0 (off) or >= 2 and filter_trim "
            f">= 0, got {cfg.reward_median_window} and {cfg.filter_trim}"
        )
    if cfg.batch_norm not in BATCH_NORM_CHOICES:
        raise ValueError(
            f"batch_norm must be one of {BATCH_NORM_CHOICES}, got {cfg.batch_norm!r}"
        )
    if cfg.detector_input not in DETECTOR_INPUTS:
        raise ValueError(
            f"detector_input must be one of {DETECTOR_INPUTS}, got "
            f"{cfg.detector_input!r}"
        )
    if cfg.detector_center not in CENTERS:
        raise ValueError(
            f"detector_center must be one of {CENTERS}, got {cfg.detector_center!r}"
        )
    if cfg.collector not in ("async", "sync"):
        raise ValueError(f"collector must be 'async' or 'sync', got {cfg.collector!r}")
    if cfg.eval_only and not cfg.checkpoint:
        raise ValueError(
            "--eval-only needs --checkpoint PATH (a run's checkpoint folder)"
        )


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def main(cfg: Config) -> dict:
    validate(cfg)
    torch.set_num_threads(cfg.threads)
    run_dir = Path(cfg.run_dir or f"runs/ddpg_{cfg.reward}_s{cfg.seed}")
    if not (cfg.resume or cfg.eval_only) and (run_dir / "checkpoint").exists():
        raise FileExistsError(
            f"{run_dir} already holds a run with a checkpoint: pass --resume to "
            "continue it, or choose another --run-dir"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    print(json.dumps(dataclasses.asdict(cfg), indent=2))
    if not cfg.eval_only:
        save_config(cfg, run_dir / "config.json")

    # seeds: Python, NumPy, torch here; each env gets its own seeded generator
    seed_everything(cfg.seed)

    # env + transforms (the reward case is a choice of transforms)
    env = build_env(cfg, object_set="train", seed=cfg.seed, training=True)

    # agent: actor, critic, exploration, loss, target updater, optimizers; seeded
    # again so that a first-use autoencoder pretraining does not shift its streams
    seed_everything(cfg.seed)
    agent = Agent(cfg, env)
    if cfg.eval_only:
        env.close()
        agent.load_policy(Path(cfg.checkpoint))
        return evaluate_and_report(cfg, agent, run_dir)

    # logs, buffer, resume, then Algorithm 1's loop through a TorchRL collector
    logs = Logs(run_dir, wandb=cfg.wandb)
    start = time.time()
    make_env = TrainEnvMaker(cfg, seed=cfg.seed, autoencoders=autoencoders_of(env))
    env.close()  # the collector builds its own (here or in its worker process)
    finished = collect_and_learn(cfg, make_env, agent, logs, run_dir, fingerprint(cfg))
    logs.close()
    if not finished:
        print(
            f"stopped at step {cfg.stop_after} (--stop-after); continue with --resume"
        )
        return {}
    print(f"training done in {time.time() - start:.0f} s")
    return evaluate_and_report(cfg, agent, run_dir)


def parse_args(argv: list[str] | None = None) -> Config:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=argparse.SUPPRESS,
        help="a set of defaults: 'quick' (~10 min demo), 'tiny' (tests)",
    )
    add_dataclass_arguments(parser, Config)
    return build_config(Config, vars(parser.parse_args(argv)), PRESETS)


if __name__ == "__main__":
    main(parse_args())
