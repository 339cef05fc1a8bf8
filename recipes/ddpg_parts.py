"""The pieces of ``ddpg_filtered.py``: env assembly, agent, logs, Algorithm 1's loop.

Kept beside the recipe (not in the package) because they *are* the recipe: the
choice of TorchRL components. ``ddpg_filtered.py`` holds the config and ``main``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import (
    Compose,
    ExcludeTransform,
    InitTracker,
    RewardSum,
    Transform,
    TransformedEnv,
)
from torchrl.modules import AdditiveGaussianModule, ValueOperator
from torchrl.objectives import DDPGLoss

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.models.actor_critic import FixationActor, FixationCritic, NetConfig
from fixrl.pretrain import (
    GridSpec,
    PretrainConfig,
    load_autoencoders,
    load_background,
    pretrain,
)
from fixrl.training.checkpoint import (
    load_checkpoint,
)
from fixrl.training.target_update import HardUpdateEvery
from fixrl.transforms import (
    AnomalyDetection,
    DownsampleColor,
    DownsampleGray,
    FixationReward,
    VergencePenalty,
)
from fixrl.transforms.detection_change import CAMERA_JOINTS, DetectionChange
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.reward_median import RewardMedianFilter

OBS_KEYS = (keys.GRAY_LEFT, keys.GRAY_RIGHT, keys.JOINTS)


def build_env(
    cfg,
    *,
    object_set: str,
    seed: int,
    training: bool,
    detect: bool | None = None,
    autoencoders=None,
) -> TransformedEnv:
    """The env and the transforms of the reward case, in one ``Compose``.

    filtered / noisy: gray -> detection -> eqs. 7-8 -> vergence -> Delta Det;
    supervised: eqs. 9-10 from the true projection. The GP filter that reads Delta Det
    (``make_gp_filter``) runs in the learner's process on the collected transitions,
    so that an asynchronous collector can render in another process while the filter
    state stays where it is checkpointed. Training envs drop the RGB pixels once the
    gray images are made (nothing downstream reads them). Evaluation envs
    (``training=False``) need only the gray images (and keep the pixels, for videos).
    """
    base = StereoFixationEnv(
        object_set,
        seed=seed,
        max_steps=cfg.episode_steps,
        image_size=cfg.image_size,
        max_step_rad=cfg.max_step_rad,
    )
    transforms: list[Transform] = [InitTracker(), DownsampleGray()]
    weak = cfg.reward in ("filtered", "noisy")
    colour = cfg.detector_input == "rgb"
    if detect if detect is not None else (training and weak):
        if colour:  # the colour detector's own 3-channel images
            transforms.append(DownsampleColor())
        aes = autoencoders or _autoencoders(cfg, base)
        floor = (
            load_background(base.sim.scene_hash(), detector_input=cfg.detector_input)
            if cfg.detector_floor
            else None
        )
        transforms.append(
            AnomalyDetection(aes, center=cfg.detector_center, background=floor)
        )
    if training:
        transforms.append(FixationReward() if weak else FixationReward.supervised())
        if cfg.reward_median_window:  # beyond the paper (ablation case median_reward)
            transforms.append(RewardMedianFilter(window=cfg.reward_median_window))
        if cfg.vergence_penalty:
            transforms.append(VergencePenalty())
        if weak:
            per_camera = CAMERA_JOINTS if cfg.filter_per_camera else None
            transforms.append(DetectionChange(camera_joints=per_camera))
        dropped = [keys.PIXELS_LEFT, keys.PIXELS_RIGHT]
        if colour and weak:
            dropped += [keys.COLOR_LEFT, keys.COLOR_RIGHT]
        transforms += [RewardSum(), ExcludeTransform(*dropped)]
    return TransformedEnv(base, Compose(*transforms))


def make_gp_filter(cfg) -> GPOutlierFilter | None:
    """Algorithm 1's filter for the weak reward cases (a pass-through for 'noisy',
    which still fits the GP and counts what it would drop); None for 'supervised'."""
    if cfg.reward not in ("filtered", "noisy"):
        return None
    return GPOutlierFilter(
        n_gp=cfg.n_gp,
        threshold_px=cfg.filter_threshold_px,
        enabled=cfg.reward == "filtered",
        trim_iterations=cfg.filter_trim,
        likelihood=cfg.gp_likelihood,
    )


@dataclass
class TrainEnvMaker:
    """Picklable ``build_env`` for a training env: what an asynchronous collector
    calls in its worker process. ``generator_state`` (the env's episode generator,
    from a checkpoint) makes a resumed synchronous run replay the same episodes."""

    cfg: object
    seed: int
    autoencoders: object = None
    generator_state: object = None
    render_threads: int | None = None
    """Mesa llvmpipe rasterizer threads (``LP_NUM_THREADS``) of the process that
    calls this; set before its first GL context. 1 in an async worker: a second
    render thread steals the learner's core (async training 56 -> 60 it/s here),
    although alone two threads render faster."""

    def __call__(self) -> TransformedEnv:
        if self.render_threads is not None:
            os.environ["LP_NUM_THREADS"] = str(self.render_threads)
        env = build_env(
            self.cfg,
            object_set="train",
            seed=self.seed,
            training=True,
            autoencoders=self.autoencoders,
        )
        if self.generator_state is not None:
            env.base_env.set_generator_state(self.generator_state)
        return env


def _autoencoders(cfg, base: StereoFixationEnv):
    """The pretrained per-camera autoencoders; trains them first if none match."""
    scene, mode = base.sim.scene_hash(), cfg.detector_input
    try:
        return load_autoencoders(scene, detector_input=mode)
    except FileNotFoundError as missing:
        print(f"{missing}\n-> pretraining them now (SII-C1a)")
    grid = GridSpec(
        n_pan=cfg.ae_grid,
        n_tilt=cfg.ae_grid,
        image_size=cfg.image_size,
        detector_input=mode,
    )
    extra = {"epochs": cfg.ae_epochs} if cfg.ae_epochs else {}
    pretrain(PretrainConfig(grid=grid, progress=cfg.progress, **extra))
    return load_autoencoders(scene, detector_input=mode)


def autoencoders_of(env: TransformedEnv):
    """The autoencoders an env's ``AnomalyDetection`` uses (None without one)."""
    found = [t for t in env.transform if isinstance(t, AnomalyDetection)]
    return list(found[0].autoencoders) if found else None


class Agent:
    """pi_theta, Q_phi (+ target Q_T), exploration, DDPGLoss, updater, optimizers."""

    def __init__(self, cfg, env: TransformedEnv):
        self.cfg = cfg
        device = torch.device(cfg.device)
        net = NetConfig(batch_norm=cfg.batch_norm)
        # channels-last conv weights: oneDNN's preferred layout (updates ~4 % faster)
        layout = dict(memory_format=torch.channels_last)
        self.critic_net = FixationCritic(cfg.max_step_rad, net).to(device, **layout)
        # shared trunk: pi reads Q's convolutional features, gradient stopped
        trunk = self.critic_net.trunk if cfg.shared_trunk else None
        self.actor_net = FixationActor(cfg.max_step_rad, net, trunk=trunk).to(
            device, **layout
        )
        self.actor = TensorDictModule(
            self.actor_net, in_keys=list(OBS_KEYS), out_keys=[keys.ACTION]
        )
        self.critic = ValueOperator(self.critic_net, in_keys=[*OBS_KEYS, keys.ACTION])
        # constant zero-mean Gaussian noise (Algorithm 1, line 9), clamped to the spec
        self.noise = AdditiveGaussianModule(
            env.action_spec,
            sigma_init=1.0,
            sigma_end=1.0,
            mean=0.0,
            std=cfg.exploration_std,
            action_key=keys.ACTION,
            safe=True,
            device=device,
        )
        self.explore = TensorDictSequential(self.actor, self.noise)
        # target network for Q only (SII-A3): delay_value=True, delay_actor=False
        self.loss = DDPGLoss(
            self.actor,
            self.critic,
            delay_actor=False,
            delay_value=True,
            loss_function=cfg.critic_loss,
        )
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.updater = HardUpdateEvery(self.loss, every=cfg.target_update_every)
        # fused Adam: one kernel per step instead of a dozen per parameter (the
        # for-each Adam cost 0.7 ms per step at these sizes, fused 0.2 ms)
        self.critic_opt = torch.optim.Adam(
            self.loss.value_network_params.values(True, True),
            lr=cfg.critic_lr,
            fused=True,
        )
        # a shared trunk is trained by Q's loss and stepped by Q's optimizer only
        critic_ids = {id(p) for p in self.loss.value_network_params.values(True, True)}
        actor_params = [
            p
            for p in self.loss.actor_network_params.values(True, True)
            if id(p) not in critic_ids
        ]
        opt = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD}.get(
            cfg.actor_optimizer
        )
        if opt is None:
            raise ValueError(
                f"actor_optimizer must be 'adam' or 'sgd', got {cfg.actor_optimizer!r}"
            )
        extra = {"fused": True} if opt is torch.optim.Adam else {}
        self.actor_opt = opt(actor_params, lr=cfg.actor_lr, **extra)
        self.n_updates = 0
        self.eval_mode()

    def eval_mode(self) -> None:
        """BatchNorm in inference mode for single-frame collection (NOTES-torchrl)."""
        self.actor_net.eval()
        self.critic_net.eval()

    def train_mode(self) -> None:
        self.actor_net.train()
        self.critic_net.train()

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One DDPG iteration: eq. 3 targets, the L2 critic loss, eq. 4's actor step."""
        out = self.loss(batch.to(self.cfg.device))
        self.critic_opt.zero_grad(set_to_none=True)
        self.actor_opt.zero_grad(set_to_none=True)
        # the actor loss reads a detached critic and the target is detached: one
        # backward pass gives each network exactly its own gradient
        (out["loss_value"] + out["loss_actor"]).backward()
        self.critic_opt.step()
        self.actor_opt.step()
        self.updater.step()
        self.n_updates += 1
        return {
            "loss_value": out["loss_value"].item(),
            "loss_actor": out["loss_actor"].item(),
            "q_value": out["pred_value"].mean().item(),
        }

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "updater": self.updater.state_dict(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.updater.load_state_dict(state["updater"])
        self.n_updates = state["n_updates"]

    def load_policy(self, checkpoint: Path) -> None:
        self.load_state_dict(load_checkpoint(checkpoint, buffer=None)["agent"])
