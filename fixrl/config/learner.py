"""The fixation learner's options (``recipes/ddpg_filtered.py``), typed, in one place.

``LearnerConfig`` is the single source of truth of the learner's choices: its
``Literal`` fields become the ``--help`` choices, ``validate`` checks the rest,
``PRESETS`` are named sets of defaults, and ``RUNTIME_OPTIONS`` / ``EVAL_OPTIONS``
say which options may change across a resume (the fingerprint ignores them) and
which ones the sweep (``recipes/ablation_noise.py``) re-evaluates instead of
retraining.
"""

from __future__ import annotations

import math
import random
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch

from fixrl.cli import build_config, dataclass_parser
from fixrl.config.scene_options import parse_scene, parse_scene_changes, scene_at
from fixrl.constants import EPISODE_STEPS, FULL_IMAGE_SIZE, GRAY_SIZE, MAX_STEP_RAD
from fixrl.envs.objects import at_scales, load_object_set
from fixrl.models.actor_critic import BatchNormPlacement
from fixrl.options import (
    NON_EMPTY,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Range,
    check_fields,
)
from fixrl.pretrain.occluders import MIN_OCCLUDER_SIZE, OCCLUDER_SIZE
from fixrl.transforms.anomaly import DetectorCenter
from fixrl.transforms.gp_fit import GPLikelihood
from fixrl.transforms.grayscale import DetectorInput

NAMED_SETS = ("train", "test", "eval")
"""The object sets Algorithm 2 knows by name (``fixrl.envs.objects``)."""

RewardCase = Literal["filtered", "noisy", "supervised"]
"""The paper's three reward cases (SIII-C): r_wf, r_w and r_s."""


@dataclass
class LearnerConfig:
    """Options of the fixation learner; defaults: the paper's (Table I) or noted.

    Six defaults are fixrl's own learner since 0.3.0, each measured (three seeds at
    the full budget, docs/results/table2_combined/): N_b = 32, a warm-up of 1,000
    uniform steps before the updates, standardised policy images, both learning
    rates and the exploration noise annealed over the run. ``PAPER_LEARNER`` holds
    the paper's values of those options (the ``paper`` case of the sweep)."""

    reward: RewardCase = "filtered"
    """Reward case: 'filtered' (weak reward + GP filter), 'noisy' (weak, unfiltered) or
    'supervised' (eqs. 9-10 from the true projection)."""
    total_steps: PositiveInt = 150_000
    """N_tot: training iterations = env steps, one DDPG update each (Table I)."""
    episode_steps: PositiveInt = EPISODE_STEPS
    """N_eps: steps per episode (Table I)."""
    batch_size: Annotated[int, Range(2)] = 32
    """N_b: transitions per DDPG update (Table I: 16; 32 since 0.3.0)."""
    exploration_std: NonNegativeFloat = 0.05
    """Std of the zero-mean Gaussian exploration noise at the start, in radians per
    joint step (the paper's constant epsilon = 0.02 has no unit, see
    docs/learner.md; 0.05 decaying since 0.3.0)."""
    exploration_std_end: NonNegativeFloat | None = 0.005
    """Beyond the paper: the std the noise decays to, linearly over
    exploration_decay_steps env steps, then holds (<= exploration_std; none: constant,
    the paper's)."""
    exploration_decay_steps: PositiveInt | None = None
    """Env steps of the linear decay to exploration_std_end (none: the whole run,
    total_steps)."""
    max_step_rad: Annotated[float, Range(0, math.pi, low_open=True)] = MAX_STEP_RAD
    """Bound of each action component |Delta J_i| (rad)."""
    gamma: Annotated[float, Range(0, 1, high_open=True)] = 0.5
    """Discount factor (not given in the paper; 0.5 learnt faster than 0.9 in the
    quick supervised comparison of docs/learner.md)."""
    n_step: PositiveInt = 1
    """Beyond the paper: n-step returns (1: the paper's one-step target of eq. 3);
    an n-step transition is kept only when its n one-step transitions are
    inliers (fixrl.ddpg.n_step)."""
    updates_per_step: PositiveInt = 1
    """Beyond the paper: DDPG updates per env step (1: Algorithm 1's one update per
    step)."""
    twin_critics: bool = False
    """Beyond the paper, TD3's clipped double Q: a second head of Q on its trunk, the
    target the smaller of the two target heads (False: the paper's one Q)."""
    target_noise: NonNegativeFloat = 0.0
    """Beyond the paper, TD3's target-policy smoothing: std (rad) of the Gaussian
    noise on pi(s') in the target, clipped at 2.5 std (<= max_step_rad; 0: the
    paper's target)."""
    actor_update_every: PositiveInt = 1
    """Beyond the paper, TD3's delayed actor: pi steps on every d-th update only (1:
    every update, the paper's; TD3 uses 2)."""
    target_update_every: PositiveInt = 100
    """K: the target Q_T copies Q_phi every K updates (not given in the paper)."""
    critic_lr: PositiveFloat = 1e-3
    """Adam learning rate of Q_phi."""
    actor_lr: PositiveFloat = 1e-4
    """Learning rate of pi_theta (hand-tuned in the paper)."""
    lr_end_factor: Annotated[float, Range(0, 1, low_open=True)] = 0.1
    """Beyond the paper: both learning rates decay linearly over the run's updates
    to this fraction of their start (1: constant, the paper's; 0.1 since 0.3.0)."""
    actor_optimizer: Literal["adam", "sgd"] = "adam"
    """Optimizer of pi_theta: 'adam' or 'sgd'."""
    buffer_size: PositiveInt = 100_000
    """Capacity of the circular transition buffer T_buf."""
    learning_starts: NonNegativeInt = 1000
    """Updates start once the buffer holds this many transitions (500 before 0.3.0)."""
    random_steps: NonNegativeInt = 1000
    """Beyond the paper: the first this many env steps act uniformly at random over
    the action box (TorchRL's ``init_random_frames``; SB3's and TD3's warm-up), a
    multiple of frames_per_batch. 0: the paper's, pi and its noise from the first
    step (1000 since 0.3.0)."""
    frames_per_batch: PositiveInt = 5
    """Env steps collected between two rounds of updates (as many updates as steps)."""
    n_gp: PositiveInt = 1000
    """N_gp: transitions seen before the GP filter is fitted (Algorithm 1, line 16)."""
    detector_input: DetectorInput = "rgb"
    """What the anomaly detector reads: 'rgb' (50 x 50 colour, beyond the paper: sees
    objects whose luminance matches the table's) or 'gray' (50 x 50 gray, the paper's
    SII-C1a); docs/reward.md. The policy reads gray images either way."""
    detector_center: DetectorCenter = "silhouette"
    """The detection P_O: 'silhouette' (the default since 0.3.0: the blob around the
    KDE argmax grown to the background's level with saturating weights, so that the
    object's colour contrast does not pull its centre; ``fixrl.transforms.centre``),
    'blob' (the blob's error-weighted centroid: the object's centre also where its
    surface is not, e.g. a torus) or 'kde' (the refined argmax of eqs. 5-6)."""
    detector_floor: bool = True
    """Beyond the paper: detect on the error above the empty scene's own error at
    the camera's pose (``BackgroundErrors``), which removes the table edges, legs and
    floor squares the autoencoder never reconstructs well. False: the paper's E."""
    ae_occluders: Annotated[float, Range(0, 1)] = 0.5
    """Beyond the paper: read the denoising autoencoders, pretrained with this share
    of their inputs carrying a random occluder and the clean render as the target
    (``python -m fixrl.pretrain --occluders``; ``fixrl.pretrain.occluders``), which
    reconstruct the empty table through an object, so that a large one does not
    degrade the whole view's error (0.5 since 0.3.0). 0: the paper's plain
    reconstruction loss."""
    ae_occluder_size: Annotated[float, Range(MIN_OCCLUDER_SIZE, 1)] = OCCLUDER_SIZE
    """With ae_occluders: the largest occluder's diameter, a share of the image side."""
    filter_threshold_px: PositiveFloat = 10.0
    """th: removal threshold on |Delta Det - f(||Delta q||)| in 200x200 pixels."""
    filter_per_camera: bool = True
    """Regress each camera's Delta Det on the norm of *its own* joints' step (pan, tilt)
    instead of the whole ||Delta q||: the other camera's pan does not move it (beyond
    the paper; docs/filter.md). False: the paper's literal input."""
    filter_two_step: bool = False
    """Beyond the paper: keep a flagged transition when the one before it was flagged
    and the detections two steps apart agree with the move between them, so that an
    isolated impulse costs one transition, not two (docs/filter.md). False: the
    paper's one-transition test."""
    vergence_penalty: bool = True
    """Add the vergence penalty term (SIII-C, first trick)."""
    reward_exponent: Annotated[float, Range(0, 1, low_open=True)] = 1.0
    """Beyond the paper: each camera's reward r = 1 - 2 (d / d_max)^p (eqs. 7 and 9
    with the distance d to the image centre raised to p); 1: the paper's affine
    reward. Below 1 the reward is steeper near fixation, where the affine one
    separates a 2 px error from the exact fixation by 0.03 per camera, less than the
    critic resolves (docs/results/precision/q_landscape/)."""
    detection: Literal["autoencoder", "exact"] = "autoencoder"
    """Beyond the paper, for the controlled impulse study: the weak reward's P_O from
    the 'autoencoder' detector (SII-C1, --detector-input) or 'exact' (the true
    projection, corrupted only by --impulse-rate; no autoencoder is needed)."""
    impulse_rate: Annotated[float, Range(0, 1, high_open=True)] = 0.0
    """Beyond the paper: per camera, the share of steps whose detection
    ``ImpulseNoise`` replaces by a random point of the image (0: none)."""
    impulse_run_length: PositiveInt = 1
    """Steps an impulse holds its wrong position (1: isolated impulses)."""
    image_size: Annotated[int, Range(16)] = FULL_IMAGE_SIZE
    """Camera image side (200 in the paper; small for tests)."""
    policy_input: Literal["gray", "rgb", "fovea", "anomaly", "gray_anomaly"] = "anomaly"
    """What pi and Q read: 'gray' (two gray images, the paper's SII-C1a), or beyond
    the paper 'anomaly' (the default since 0.3.0: per camera the detector's error
    map above its floor, what is not the empty table, whatever its colour or size;
    ``fixrl.transforms.error_map_images``; every run, the supervised one and the
    evaluation included, then runs the detector), 'rgb' (two colour images, which
    show objects whose luminance matches the table's), 'fovea' (per camera two gray
    channels, the whole frame and its central --policy-fovea-px square at the same
    size: a finer view where fixation is judged; ``fixrl.transforms.FoveatedGray``)
    or 'gray_anomaly' (the gray image and the error map, two channels per camera)."""
    policy_fovea_px: Annotated[int, Range(8, FULL_IMAGE_SIZE)] = GRAY_SIZE
    """Beyond the paper, with --policy-input fovea: side in camera pixels of the
    central square of each frame that pi and Q also read, resized to
    --policy-image-size (50: the centre at the camera's full resolution, 4x finer
    than the 50 x 50 whole frame)."""
    policy_color_augment: bool = False
    """Beyond the paper, with --policy-input rgb: each sampled transition's colour
    channels permuted at random, the same for both cameras and s, s' (the target
    never moves; fixrl.ddpg.augment), so that pi does not tie fixation to the
    training objects' colours."""
    policy_normalize: bool = True
    """Beyond the paper: pi and Q standardise each camera's image (zero mean, unit
    variance) before their trunk, so that a change of light's level does not change
    what they read (``fixrl.models.actor_critic.StandardizedTrunk``). False: the
    paper's raw intensities (True since 0.3.0)."""
    policy_image_size: Annotated[int, Range(16, FULL_IMAGE_SIZE)] = GRAY_SIZE
    """Beyond the paper: side of the gray images pi and Q read (50: the paper's
    50 x 50, SII-C1a); another size needs --detector-input rgb, since the gray
    detector reads the policy's 50 x 50 images."""
    scene: tuple[str, ...] = ()
    """Beyond the paper: the scene the run starts in, as SceneConfig field=value
    words, e.g. distractors=4 table=checker light_intensity=0.8 (fixrl.envs.
    scene_variation; none: the paper's scene). Distractors are part of the empty
    table the autoencoders learn."""
    scene_changes: tuple[str, ...] = ()
    """Beyond the paper: scene changes during training, STEP:field=value words (the
    words of one step make one change), e.g. 50000:light_intensity=0.6
    50000:light_azimuth_deg=30. The autoencoders keep the starting scene's; the
    evaluation runs in the scene after the last change."""
    object_scales: Annotated[tuple[PositiveFloat, ...], NON_EMPTY] = (1.0,)
    """Beyond the paper: the training objects, each at each of these scales (every
    size parameter times the factor), one drawn with the object per episode, e.g.
    0.5 1 1.5; the evaluation sets keep their sizes. 1: the paper's objects."""
    eval_episodes: PositiveInt = 2000
    """Algorithm 2's N_tot test episodes, on each object set."""
    eval_sets: Annotated[tuple[str, ...], NON_EMPTY] = ("train", "test")
    """Object sets of Algorithm 2: 'train', 'test', 'eval' (evaluation only: shapes,
    sizes and colours no run trains on) or paths of object-set JSON files
    (``fixrl.envs.objects``); each gets its Table II row and per-object table."""
    video_episodes: NonNegativeInt = 3
    """Evaluation episodes rendered into evaluation.gif (0: none)."""
    eval_workers: NonNegativeInt = 0
    """Processes that run Algorithm 2's episodes (0: one per CPU core; 1: in this
    process). Each episode has its own seed: the errors do not depend on it."""
    greedy_eval_every: NonNegativeInt = 5000
    """Steps between greedy evaluations during training (and one at the last step),
    the learning curve of the policy itself (0: off; fixrl.evaluation.greedy_curve)."""
    greedy_eval_episodes: PositiveInt = 10
    """Greedy episodes of each evaluation during training, on fixed placements of
    the training objects."""
    checkpoint_every: PositiveInt = 10_500
    """Steps between checkpoints (a multiple of episode_steps and frames_per_batch)."""
    log_every: PositiveInt = 175
    """Steps between metric log lines."""
    seed: Annotated[int, Range(0, 2**32 - 1)] = 0
    """Seed of Python, NumPy, torch and the envs."""
    device: str = "cpu"
    """Torch device of the learner ('cpu' or 'cuda')."""
    threads: PositiveInt = 1
    """torch intra-op threads (1: two threads collapse when the other core is busy)."""
    batch_norm: BatchNormPlacement = "none"
    """BatchNorm (SIII-B) in the actor and critic: 'all' (after each convolution and
    the heads' first layer: the paper's), 'head' (the heads' first layer only) or
    'none' (default: at N_b = 16 its train/eval mismatch moved the greedy policy's
    fixed point by ~8 px, docs/learner.md)."""
    trunk: Literal["conv", "keypoints"] = "conv"
    """Beyond the paper: the convolutional trunk of pi and Q, 'conv' (stride-2
    convolutions, flattened) or 'keypoints' (per camera, a spatial softmax: the
    expected image position of each feature map; fixrl.models.keypoints)."""
    shared_trunk: bool = True
    """Beyond the paper: pi reads Q's convolutional trunk (its features with the
    gradient stopped) instead of training its own from dQ/da alone (docs/learner.md);
    False: two trunks, as in Fig. 3."""
    collector: Literal["async", "sync"] = "async"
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
    """For --eval-only: a run's checkpoint folder or a policy file (--export-policy);
    the policy's own network settings are used (POLICY_OPTIONS)."""
    export_policy: str = ""
    """Also write the trained (or, with --eval-only, the loaded) policy to this file:
    actor weights and network settings only, safe to share ('': none)."""
    wandb: bool = True
    """Write offline wandb logs into the run folder."""
    progress: bool = True
    """Show tqdm progress bars."""
    ae_grid: Annotated[int, Range(2)] = 100
    """Pretraining grid side per camera when autoencoders must be trained first."""
    ae_epochs: NonNegativeInt = 0
    """Autoencoder epochs when they must be trained first (0: pretraining default)."""
    stop_after: NonNegativeInt = 0
    """Stop after the checkpoint at this step, as if killed (tests resume; 0: off)."""
    filter_trim: NonNegativeInt = 0
    """Beyond the paper: GP fit -> drop flagged -> refit, this many times (0: off)."""
    gp_likelihood: GPLikelihood = "student_t"
    """GP fit likelihood: 'student_t' (robust to the impulses in the N_gp training
    transitions; beyond the paper, see docs/filter.md) or 'gaussian' (the paper)."""
    critic_loss: Literal["l2", "l1", "smooth_l1"] = "l2"
    """Critic loss of DDPGLoss: 'l2' (the paper), 'l1' or 'smooth_l1' (Huber)."""
    adapt_background: bool = False
    """Beyond the paper (its future work): online updates of the autoencoders from
    the run's own frames, the detected object's disc left out of the loss
    (fixrl/pretrain/adaptive.py); needs --collector sync (the env's autoencoders
    live in this process)."""
    adapt_every: PositiveInt = 500
    """Env steps between two rounds of autoencoder updates."""
    adapt_updates: NonNegativeInt = 1
    """Adam steps per round (0: the drift is measured, nothing is updated)."""
    adapt_batch: PositiveInt = 32
    """Frames per camera in each update."""
    adapt_lr: PositiveFloat = 1e-4
    """Adam learning rate of the updates."""
    adapt_mask_px: PositiveFloat = 20.0
    """Radius (full-frame px) of the disc around each detection left out of the
    loss."""
    adapt_trim: Annotated[float, Range(0, 1, high_open=True)] = 0.0
    """Share of each frame's pixels with the largest error above the background
    floor also left out of the loss (``trim_keep``): the target where the
    detection missed it (0: the detection's disc only)."""
    adapt_hold: bool = False
    """Through a detection's jump that the move does not explain (the GP filter's
    test per camera), keep the disc where the detection was before it, until the
    detection comes back within filter_threshold_px or the episode ends: what it
    jumped to (a distractor moved since pretraining) is learned as background
    instead of masked in every frame it wins (beyond the paper)."""
    adapt_memory: PositiveInt = 2000
    """Recent frames per camera the updates draw from."""
    adapt_overlap: bool = False
    """Run each round of updates on a second thread, on a copy of the autoencoders
    that the detector takes over at the next round (one round later): a sync run's
    second core does the updates while the first collects and learns. The detector
    then leaves torch's global oneDNN flag alone (its small-batch forward would
    switch it under the round's thread and change that thread's rounding: the
    resume mismatch of the first version). false (the default): in line, taken at
    once. Both resume bitwise (tested)."""
    adapt_drift_reference: Literal["first_frames", "pretraining"] = "first_frames"
    """What the background drift is measured against: 'first_frames', the run's
    first adapt_every frames; 'pretraining', the empty scene's error at each
    frame's pose in the background floor's maps (needs --detector-floor true). On
    the light-change detection study the second read 1.84 at its first window (the
    first frames 1.48) and 0.98-1.25 before the change (0.86-0.97):
    docs/results/changing_scene/README.md."""
    adapt_pause_drift: NonNegativeFloat = 0.0
    """While the background drift of either camera is above this ratio, the learner
    stores no transition and makes no update: their rewards come from a detector
    the scene has left, and a policy trained on them learns the detector's errors;
    pi keeps acting, so that the autoencoders adapt on its frames (0: never
    pause; otherwise above 1, the drift's level before a change)."""
    adapt_floor_rate: Annotated[float, Range(0, 1)] = 0.0
    """How far each frame moves the background floor of its nearest grid pose
    towards the adapted autoencoders' error outside the blob (0: the floor stays
    the pretrained one; e.g. 0.05 to have it follow)."""
    repretrain_on_change: bool = False
    """The upper bound of a changing scene: at each of --scene-changes the detector
    becomes the one pretrained on the new empty scene (pretrained at the start when
    none is cached; a simulator's privilege: it needs the object removed). Needs
    --collector sync."""
    reward_median_window: NonNegativeInt = 0
    """Beyond the paper: median of each camera's reward term over the last k steps of
    the episode (after ref. [11]; 0: off, else k >= 2)."""


NONE_MEANS = {"exploration_decay_steps": "total_steps"}
"""Options whose None stands for another option's value: the noise decays over the
whole run."""


def resolved_values(values: dict) -> dict:
    """A config's option values (``vars``, ``asdict`` or a saved config's) with each
    None of ``NONE_MEANS`` filled in, so that two configs that run alike compare and
    hash alike (the checkpoint fingerprint, a sweep's check of a run folder)."""
    out = dict(values)
    for name, other in NONE_MEANS.items():
        if out.get(name) is None and other in out:
            out[name] = out[other]
    return out


def noise_decay_steps(cfg: LearnerConfig) -> int:
    """Env steps of the exploration noise's decay (``exploration_decay_steps``, the
    whole run when None)."""
    return resolved_values(vars(cfg))["exploration_decay_steps"]


PLAIN_COLOUR_DETECTOR = {"ae_occluders": 0.0, "detector_center": "blob"}
"""0.2.0's colour detector, the 0.3.0 default's first, on the options whose defaults
changed since: the paper's plain autoencoders and the blob's centroid."""
PAPER_LEARNER = {
    "batch_size": 16,
    "exploration_std": 0.02,
    "exploration_std_end": None,
    "exploration_decay_steps": 100_000,  # inert at a constant noise; 0.2.0's value
    "lr_end_factor": 1.0,
    "learning_starts": 500,
    "random_steps": 0,
    "policy_normalize": False,
    "policy_input": "gray",
    **PLAIN_COLOUR_DETECTOR,
}
"""The learner before 0.3.0, on the options whose defaults changed then: Table I's
N_b = 16 and constant epsilon = 0.02, constant learning rates, pi and its noise from
the first step, the gray images at their raw intensities (the paper's), updates
from 500 transitions (the paper gives none), and 0.2.0's colour detector (the plain
autoencoders, the blob's centroid): part of the ``paper`` case of the sweep
(``fixrl.experiments.cases``), whose detector is then the paper's."""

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
        "greedy_eval_every": 175,
        "greedy_eval_episodes": 2,
        "buffer_size": 2000,
        "ae_grid": 8,
        "ae_epochs": 2,
        "random_steps": 0,  # the warm-up would outlast the 350 steps
        "collector": "sync",  # bitwise reproducible, also across a resume
        "eval_workers": 1,  # a few episodes: not worth spawning processes
    },
}


RUNTIME_OPTIONS = frozenset(
    {
        "resume",
        "eval_only",
        "checkpoint",
        "export_policy",
        "run_dir",
        "progress",
        "device",
        "threads",
        "wandb",
        "stop_after",
        "collector",
        "eval_workers",
        "greedy_eval_every",
        "greedy_eval_episodes",
    }
)
"""Options that say how a run is executed, not what it learns: they may change across
a resume (a resumed run in a moved folder is the same run)."""

EVAL_OPTIONS = frozenset({"eval_episodes", "video_episodes", "eval_sets"})
"""Options of Algorithm 2 only: changing them re-evaluates a run, never retrains it."""


def validate(cfg: LearnerConfig) -> None:
    """A ``ValueError`` that names the option, its value and the fix, for any option
    of the wrong type, outside its choices or range (``check_fields``: the ranges are
    in the field types), or inconsistent with another option."""
    check_fields(cfg)
    try:  # every scheduled scene is checked here, before the run starts
        scene_at(parse_scene(cfg.scene), parse_scene_changes(cfg.scene_changes), None)
    except ValueError as err:
        raise ValueError(
            f"scene={cfg.scene!r}, scene_changes={cfg.scene_changes!r}: {err}"
        ) from None
    period = int(np.lcm(cfg.episode_steps, cfg.frames_per_batch))
    if cfg.checkpoint_every % period:
        raise ValueError(
            f"checkpoint_every={cfg.checkpoint_every} must be a multiple of "
            f"{period} (episode_steps and frames_per_batch) so that checkpoints "
            "fall on episode boundaries"
        )
    if cfg.random_steps % cfg.frames_per_batch:
        raise ValueError(
            f"random_steps={cfg.random_steps} must be a multiple of frames_per_batch="
            f"{cfg.frames_per_batch}: the collector switches from random actions to "
            "pi between two batches (--random-steps)"
        )
    if cfg.random_steps > cfg.total_steps:
        raise ValueError(
            f"random_steps={cfg.random_steps} exceeds total_steps={cfg.total_steps}: "
            "the run would never act with pi; pass a smaller --random-steps (0: "
            "pi from the first step)"
        )
    if cfg.n_gp % cfg.frames_per_batch:
        raise ValueError(
            f"n_gp={cfg.n_gp} must be a multiple of frames_per_batch="
            f"{cfg.frames_per_batch}: the GP is fitted between two collected batches"
        )
    if cfg.adapt_background and (
        cfg.collector != "sync"
        or cfg.reward == "supervised"
        or cfg.detection != "autoencoder"
    ):
        raise ValueError(
            "adapt_background needs --collector sync and the weak reward's "
            f"autoencoders (got collector={cfg.collector!r}, reward={cfg.reward!r}, "
            f"detection={cfg.detection!r}): the updates change the env's own "
            "autoencoders, in this process"
        )
    if cfg.adapt_hold and not cfg.adapt_background:
        raise ValueError(
            "adapt_hold=True holds the adaptive background's disc through jumps: "
            "add --adapt-background, or leave --adapt-hold off"
        )
    if (
        cfg.adapt_background
        and cfg.adapt_drift_reference == "pretraining"
        and not cfg.detector_floor
    ):
        raise ValueError(
            "adapt_drift_reference='pretraining' reads the background floor's maps of "
            "the empty scene, and detector_floor=False has none: pass "
            "--detector-floor true, or --adapt-drift-reference first_frames (the "
            "default)"
        )
    if cfg.adapt_pause_drift and (
        not cfg.adapt_background or cfg.adapt_pause_drift <= 1.0
    ):
        raise ValueError(
            f"adapt_pause_drift={cfg.adapt_pause_drift} needs --adapt-background and a "
            "ratio above 1 (the drift before a change is about 1), or 0 to never "
            "pause"
        )
    if cfg.repretrain_on_change and (
        cfg.collector != "sync"
        or cfg.reward == "supervised"
        or cfg.detection != "autoencoder"
        or not cfg.scene_changes
        or cfg.adapt_background
    ):
        raise ValueError(
            "repretrain_on_change needs --collector sync, the weak reward's "
            "autoencoders, --scene-changes and no --adapt-background (got "
            f"collector={cfg.collector!r}, reward={cfg.reward!r}, detection="
            f"{cfg.detection!r}, scene_changes={cfg.scene_changes!r}, "
            f"adapt_background={cfg.adapt_background}): it swaps the env's own "
            "autoencoders, in this process, at the scene's changes"
        )
    if cfg.reward_median_window == 1:
        raise ValueError(
            "reward_median_window must be 0 (off) or >= 2, got 1 "
            "(--reward-median-window)"
        )
    end = cfg.exploration_std_end
    if end is not None and end > cfg.exploration_std:
        raise ValueError(
            f"exploration_std_end={end} must not exceed exploration_std="
            f"{cfg.exploration_std}: the noise decays (--exploration-std-end)"
        )
    if cfg.policy_color_augment and cfg.policy_input != "rgb":
        raise ValueError(
            f"policy_color_augment={cfg.policy_color_augment} needs --policy-input "
            f"rgb (got policy_input={cfg.policy_input!r}): it permutes the colour "
            "channels of pi's images (--policy-color-augment)"
        )
    if cfg.policy_fovea_px != GRAY_SIZE and cfg.policy_input != "fovea":
        raise ValueError(
            f"policy_fovea_px={cfg.policy_fovea_px} needs --policy-input fovea (got "
            f"policy_input={cfg.policy_input!r}): it sizes the fovea pi reads"
        )
    if cfg.policy_input == "fovea" and cfg.policy_fovea_px > cfg.image_size:
        raise ValueError(
            f"policy_fovea_px={cfg.policy_fovea_px} exceeds the camera image "
            f"(image_size={cfg.image_size}): the fovea is a square of the frame "
            "(--policy-fovea-px)"
        )
    if cfg.policy_input in ANOMALY_INPUTS:
        if cfg.policy_image_size != GRAY_SIZE:
            raise ValueError(
                f"policy_image_size={cfg.policy_image_size} with --policy-input "
                f"{cfg.policy_input}: pi reads the detector's {GRAY_SIZE} x "
                f"{GRAY_SIZE} error maps (leave --policy-image-size at {GRAY_SIZE})"
            )
    resized = cfg.policy_image_size != GRAY_SIZE and cfg.policy_input == "gray"
    if resized and reward_spec_needs_gray(cfg):
        raise ValueError(
            f"policy_image_size={cfg.policy_image_size} needs the colour detector "
            f"(--detector-input rgb) or another reward: the gray detector reads the "
            f"policy's {GRAY_SIZE} x {GRAY_SIZE} images (--policy-image-size)"
        )
    if cfg.target_noise > cfg.max_step_rad:
        raise ValueError(
            f"target_noise={cfg.target_noise} must not exceed max_step_rad="
            f"{cfg.max_step_rad}, the action bound (--target-noise, rad)"
        )
    if cfg.n_step > cfg.episode_steps:
        raise ValueError(
            f"n_step={cfg.n_step} must not exceed episode_steps={cfg.episode_steps}: "
            "a window never crosses an episode (--n-step)"
        )
    if cfg.batch_size > cfg.buffer_size:
        raise ValueError(
            f"batch_size={cfg.batch_size} must not exceed buffer_size="
            f"{cfg.buffer_size} (--batch-size, --buffer-size)"
        )
    if not re.fullmatch(r"cpu|cuda(:\d+)?|mps", cfg.device):
        raise ValueError(
            f"device must be 'cpu', 'cuda', 'cuda:N' or 'mps', got {cfg.device!r} "
            "(--device)"
        )
    try:  # every training object fits the tabletop region at every scale
        at_scales(load_object_set("train"), cfg.object_scales)
    except ValueError as err:
        raise ValueError(f"object_scales={cfg.object_scales}: {err}") from None
    for object_set in cfg.eval_sets:
        if object_set not in NAMED_SETS and not Path(object_set).is_file():
            raise ValueError(
                f"eval_sets entry {object_set!r} must be one of {NAMED_SETS} or the "
                "path of an object-set JSON file (--eval-sets)"
            )
    weak = cfg.reward in ("filtered", "noisy")
    if (cfg.detection == "exact" or cfg.impulse_rate > 0) and not weak:
        raise ValueError(
            f"--detection {cfg.detection} / --impulse-rate {cfg.impulse_rate} "
            f"change the weak reward's detection; --reward {cfg.reward} has none: "
            "use --reward filtered or noisy"
        )
    if cfg.eval_only and not cfg.checkpoint:
        raise ValueError(
            "--eval-only needs --checkpoint PATH (a run's checkpoint folder or a "
            "policy file)"
        )
    if cfg.eval_only and not Path(cfg.checkpoint).exists():
        raise ValueError(f"--checkpoint {cfg.checkpoint}: no such file or folder")


ANOMALY_INPUTS = ("anomaly", "gray_anomaly")
"""The policy inputs made from the detector's error maps."""


def reward_spec_needs_gray(cfg: LearnerConfig) -> bool:
    """Whether the run's reward reads the gray autoencoder detector."""
    return (
        cfg.reward in ("filtered", "noisy")
        and cfg.detection == "autoencoder"
        and cfg.detector_input == "gray"
    )


def run_dir_of(cfg: LearnerConfig) -> Path:
    """The run folder: ``cfg.run_dir``, or runs/ddpg_<reward>_s<seed>."""
    return Path(cfg.run_dir or f"runs/ddpg_{cfg.reward}_s{cfg.seed}")


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch (each env seeds its own generator)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def parse_learner_args(
    argv: list[str] | None = None, description: str | None = None
) -> LearnerConfig:
    """A ``LearnerConfig`` from a command line: ``--preset`` then ``--field`` values,
    validated (a bad value fails here, before any work starts)."""
    parser = dataclass_parser(
        LearnerConfig,
        PRESETS,
        description=description,
        preset_help="a set of defaults: 'quick' (~10 min demo), 'tiny' (tests)",
    )
    cfg = build_config(LearnerConfig, vars(parser.parse_args(argv)), PRESETS)
    validate(cfg)
    return cfg


def learner_config(preset: str | None = None, **overrides) -> LearnerConfig:
    """A ``LearnerConfig`` from Python: a preset's values, then ``overrides``."""
    values = dict(overrides)
    if preset is not None:
        values["preset"] = preset
    return build_config(LearnerConfig, values, PRESETS)
