"""The DDPG agent of the fixation learner (SII-A3), assembled from TorchRL parts.

pi_theta (``FixationActor``, inverting gradients at its output) and Q_phi
(``FixationCritic``) as TensorDict modules, ``AdditiveGaussianModule`` exploration
(Algorithm 1, line 9), ``DDPGLoss`` with a target network for Q only (eq. 3, eq. 4; as
``TrunkSharingDDPGLoss``, which runs Q's trunk once per update on s),
``HardUpdateEvery`` (Q_T <- Q_phi every K updates) and the two optimizers. Beyond
the paper, TD3's three changes as options (``--twin-critics``, ``--target-noise``,
``--actor-update-every``; off by default).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import TensorSpec
from torchrl.modules import AdditiveGaussianModule, ValueOperator

from fixrl import keys
from fixrl.config.learner import LearnerConfig, noise_decay_steps
from fixrl.ddpg.augment import permute_colour_channels
from fixrl.ddpg.loss import TrunkSharingDDPGLoss
from fixrl.ddpg.replay import IMAGE_KEYS, POLICY_CHANNELS
from fixrl.ddpg.target_update import HardUpdateEvery
from fixrl.models.actor_critic import FixationActor, FixationCritic, NetConfig

OBS_KEYS = (keys.GRAY_LEFT, keys.GRAY_RIGHT, keys.JOINTS)
"""What pi and Q read: the two 50 x 50 gray images and the joints (Fig. 3)."""


def obs_keys(cfg: LearnerConfig) -> tuple[str, str, str]:
    """What pi and Q read under ``cfg.policy_input``: ``OBS_KEYS`` (gray, the
    paper's) or, beyond the paper, the two colour or foveated images and the
    joints."""
    return (*IMAGE_KEYS[cfg.policy_input], keys.JOINTS)


class Agent:
    """pi_theta, Q_phi (+ target Q_T), exploration, DDPGLoss, updater, optimizers."""

    def __init__(self, cfg: LearnerConfig, action_spec: TensorSpec):
        self.cfg = cfg
        device = torch.device(cfg.device)
        net = NetConfig(
            image_size=cfg.policy_image_size,
            in_channels=2 * POLICY_CHANNELS[cfg.policy_input],  # both cameras
            batch_norm=cfg.batch_norm,
            trunk=cfg.trunk,
            normalize=cfg.policy_normalize,
        )
        # channels-last conv weights: oneDNN's preferred layout (updates ~4 % faster)
        layout = dict(memory_format=torch.channels_last)
        self.critic_net = FixationCritic(
            cfg.max_step_rad, net, twin=cfg.twin_critics
        ).to(device, **layout)
        # shared trunk: pi reads Q's convolutional features, gradient stopped
        trunk = self.critic_net.trunk if cfg.shared_trunk else None
        self.actor_net = FixationActor(cfg.max_step_rad, net, trunk=trunk).to(
            device, **layout
        )
        self.obs_keys = obs_keys(cfg)
        self.actor = TensorDictModule(
            self.actor_net, in_keys=list(self.obs_keys), out_keys=[keys.ACTION]
        )
        self.critic = ValueOperator(
            self.critic_net, in_keys=[*self.obs_keys, keys.ACTION]
        )
        # zero-mean Gaussian noise (Algorithm 1, line 9), clamped to the spec: constant
        # (the paper's) or, beyond it, std * sigma with sigma decaying linearly from 1
        # to exploration_std_end / std (``step_noise``)
        end = cfg.exploration_std_end
        ratio = (
            1.0
            if end is None or cfg.exploration_std == 0
            else end / cfg.exploration_std
        )
        self.noise = AdditiveGaussianModule(
            action_spec,
            sigma_init=1.0,
            sigma_end=float(ratio),
            annealing_num_steps=noise_decay_steps(cfg),
            mean=0.0,
            std=cfg.exploration_std,
            action_key=keys.ACTION,
            safe=True,
            device=device,
        )
        self.explore = TensorDictSequential(self.actor, self.noise)
        # target network for Q only (SII-A3): delay_value=True, delay_actor=False;
        # DDPGLoss's losses with one trunk pass over s instead of three
        self.loss = TrunkSharingDDPGLoss(
            self.actor,
            self.critic,
            delay_actor=False,
            delay_value=True,
            loss_function=cfg.critic_loss,
            target_noise=cfg.target_noise,
        )
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.updater = HardUpdateEvery(self.loss, every=cfg.target_update_every)
        # fused Adam: one kernel per step instead of a dozen per parameter (the
        # for-each Adam cost several times more per step at these sizes)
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
        # beyond the paper: both learning rates decay linearly to lr_end_factor of
        # their start over the run's updates (1: constant, the paper's)
        updates = max(1, (cfg.total_steps - cfg.learning_starts) * cfg.updates_per_step)
        self.schedules = [
            torch.optim.lr_scheduler.LinearLR(
                o, start_factor=1.0, end_factor=cfg.lr_end_factor, total_iters=updates
            )
            for o in (self.critic_opt, self.actor_opt)
        ]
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
        """One DDPG iteration: eq. 3 targets, the L2 critic loss, eq. 4's actor step
        (beyond the paper, TD3's delayed actor: pi steps on every
        ``actor_update_every``-th iteration only)."""
        if self.cfg.policy_color_augment:  # beyond the paper: colour-invariant pi
            batch = permute_colour_channels(batch, self.obs_keys[:2])
        out = self.loss(batch.to(self.cfg.device))
        self.critic_opt.zero_grad(set_to_none=True)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_due = self.n_updates % self.cfg.actor_update_every == 0
        # the actor loss reads a detached critic and the target is detached: one
        # backward pass gives each network exactly its own gradient
        loss = out["loss_value"] + out["loss_actor"] if actor_due else out["loss_value"]
        loss.backward()
        self.critic_opt.step()
        if actor_due:
            self.actor_opt.step()
        for schedule in self.schedules:  # a factor of 1 at lr_end_factor = 1
            schedule.step()
        self.updater.step()
        self.n_updates += 1
        return {
            "loss_value": out["loss_value"].item(),
            "loss_actor": out["loss_actor"].item(),
            "q_value": out["pred_value"].mean().item(),
        }

    def step_noise(self, steps: int) -> None:
        """Advance the noise schedule by ``steps`` env steps (no-op when constant)."""
        if self.cfg.exploration_std_end is not None:
            self.noise.step(steps)

    @property
    def learning_rates(self) -> tuple[float, float]:
        """(critic, actor) learning rates of the next update."""
        return tuple(o.param_groups[0]["lr"] for o in (self.critic_opt, self.actor_opt))

    @property
    def exploration_std(self) -> float:
        """The noise std of the next step (rad)."""
        return float(self.noise.std * self.noise.sigma)

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "noise": self.noise.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "updater": self.updater.state_dict(),
            "schedules": [s.state_dict() for s in self.schedules],
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.updater.load_state_dict(state["updater"])
        self.n_updates = state["n_updates"]
        if "noise" in state:  # checkpoints before the schedule had a constant noise
            self.noise.load_state_dict(state["noise"])
        # checkpoints before the schedules had constant learning rates
        for schedule, saved in zip(
            self.schedules, state.get("schedules", ()), strict=False
        ):
            schedule.load_state_dict(saved)
