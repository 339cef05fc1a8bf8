"""The pieces of ``ddpg_filtered.py``: env assembly, agent, logs, Algorithm 1's loop.

Kept beside the recipe (not in the package) because they *are* the recipe: the
choice of TorchRL components. ``ddpg_filtered.py`` holds the config and ``main``.
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, RewardSum, Transform, TransformedEnv
from torchrl.modules import AdditiveGaussianModule, ValueOperator
from torchrl.objectives import DDPGLoss
from torchrl.record.loggers import CSVLogger, WandbLogger

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.models.actor_critic import FixationActor, FixationCritic, NetConfig
from fixrl.pretrain import GridSpec, PretrainConfig, load_autoencoders, pretrain
from fixrl.training.checkpoint import (
    load_checkpoint, read_manifest, rng_state, save_checkpoint, set_rng_state,
)
from fixrl.training.evaluation import run_test_episodes, write_eval_report
from fixrl.training.replay import make_filtered_buffer
from fixrl.training.target_update import HardUpdateEvery
from fixrl.training.video import record_episodes
from fixrl.transforms import (
    AnomalyDetection, DownsampleGray, FixationReward, VergencePenalty,
)
from fixrl.transforms.detection_change import CAMERA_JOINTS, DetectionChange
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.reward_median import RewardMedianFilter

OBS_KEYS = (keys.GRAY_LEFT, keys.GRAY_RIGHT, keys.JOINTS)
# what a transition keeps in the buffer (the pixels and the truth stay out)
STORED_KEYS = (*OBS_KEYS, keys.ACTION, ("next", keys.GRAY_LEFT), ("next", keys.GRAY_RIGHT),
               ("next", keys.JOINTS), ("next", keys.REWARD), ("next", "done"),
               ("next", "terminated"), ("next", "truncated"), ("next", keys.INLIER))


def build_env(cfg, *, object_set: str, seed: int, training: bool,
              detect: bool | None = None, autoencoders=None) -> TransformedEnv:
    """The env and the transforms of the reward case, in one ``Compose``.

    filtered: gray -> detection -> eqs. 7-8 -> vergence -> Delta Det -> GP filter;
    noisy: the same with the filter as pass-through; supervised: eqs. 9-10 from the
    true projection. Evaluation envs (``training=False``) need only the gray images.
    """
    base = StereoFixationEnv(object_set, seed=seed, max_steps=cfg.episode_steps,
                             image_size=cfg.image_size, max_step_rad=cfg.max_step_rad)
    transforms: list[Transform] = [InitTracker(), DownsampleGray()]
    weak = cfg.reward in ("filtered", "noisy")
    if detect if detect is not None else (training and weak):
        transforms.append(AnomalyDetection(autoencoders or _autoencoders(cfg, base)))
    if training:
        transforms.append(FixationReward() if weak else FixationReward.supervised())
        if cfg.reward_median_window:  # beyond the paper (ablation case median_reward)
            transforms.append(RewardMedianFilter(window=cfg.reward_median_window))
        if cfg.vergence_penalty:
            transforms.append(VergencePenalty())
        if weak:
            per_camera = CAMERA_JOINTS if cfg.filter_per_camera else None
            transforms += [DetectionChange(camera_joints=per_camera),
                           GPOutlierFilter(n_gp=cfg.n_gp, threshold_px=cfg.filter_threshold_px,
                                           enabled=cfg.reward == "filtered",
                                           trim_iterations=cfg.filter_trim,
                                           likelihood=cfg.gp_likelihood)]
        transforms.append(RewardSum())
    return TransformedEnv(base, Compose(*transforms))


def _autoencoders(cfg, base: StereoFixationEnv):
    """The pretrained per-camera autoencoders; trains them first if none match."""
    scene = base.sim.scene_hash()
    try:
        return load_autoencoders(scene)
    except FileNotFoundError as missing:
        print(f"{missing}\n-> pretraining them now (SII-C1a)")
    grid = GridSpec(n_pan=cfg.ae_grid, n_tilt=cfg.ae_grid, image_size=cfg.image_size)
    extra = {"epochs": cfg.ae_epochs} if cfg.ae_epochs else {}
    pretrain(PretrainConfig(grid=grid, progress=cfg.progress, **extra))
    return load_autoencoders(scene)


def gp_filter(env: TransformedEnv) -> GPOutlierFilter | None:
    found = [t for t in env.transform if isinstance(t, GPOutlierFilter)]
    return found[0] if found else None


class QuantizeGray(Transform):
    """Replay-buffer transform: gray images stored as uint8, sampled as float.

    A float32 50x50 stereo pair is 20 kB; as uint8 it is 5 kB, which lets the
    paper-size buffer (and its checkpoints) fit in memory and on disk.
    """

    def __init__(self):
        gray = [keys.GRAY_LEFT, keys.GRAY_RIGHT]
        gray += [("next", k) for k in gray]
        super().__init__(in_keys=gray, out_keys=gray)

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float().div_(255.0) if obs.dtype == torch.uint8 else obs

    def _inv_apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs * 255.0).round_().to(torch.uint8)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)


class Agent:
    """pi_theta, Q_phi (+ target Q_T), exploration, DDPGLoss, updater, optimizers."""

    def __init__(self, cfg, env: TransformedEnv):
        self.cfg = cfg
        device = torch.device(cfg.device)
        net = NetConfig()
        self.actor_net = FixationActor(cfg.max_step_rad, net).to(device)
        self.critic_net = FixationCritic(cfg.max_step_rad, net).to(device)
        self.actor = TensorDictModule(self.actor_net, in_keys=list(OBS_KEYS),
                                      out_keys=[keys.ACTION])
        self.critic = ValueOperator(self.critic_net, in_keys=[*OBS_KEYS, keys.ACTION])
        # constant zero-mean Gaussian noise (Algorithm 1, line 9), clamped to the spec
        self.noise = AdditiveGaussianModule(env.action_spec, sigma_init=1.0, sigma_end=1.0,
                                            mean=0.0, std=cfg.exploration_std,
                                            action_key=keys.ACTION, safe=True, device=device)
        self.explore = TensorDictSequential(self.actor, self.noise)
        # target network for Q only (SII-A3): delay_value=True, delay_actor=False
        self.loss = DDPGLoss(self.actor, self.critic, delay_actor=False, delay_value=True,
                             loss_function=cfg.critic_loss)
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.updater = HardUpdateEvery(self.loss, every=cfg.target_update_every)
        self.critic_opt = torch.optim.Adam(self.loss.value_network_params.values(True, True),
                                           lr=cfg.critic_lr)
        actor_params = list(self.loss.actor_network_params.values(True, True))
        opt = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD}.get(cfg.actor_optimizer)
        if opt is None:
            raise ValueError(f"actor_optimizer must be 'adam' or 'sgd', got {cfg.actor_optimizer!r}")
        self.actor_opt = opt(actor_params, lr=cfg.actor_lr)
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
        """One DDPG iteration: eq. 3 targets, the L2 critic loss and eq. 4's actor step."""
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
        return {"loss_value": out["loss_value"].item(), "loss_actor": out["loss_actor"].item(),
                "q_value": out["pred_value"].mean().item()}

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "actor_opt": self.actor_opt.state_dict(), "updater": self.updater.state_dict(),
                "n_updates": self.n_updates}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.updater.load_state_dict(state["updater"])
        self.n_updates = state["n_updates"]

    def load_policy(self, checkpoint: Path) -> None:
        self.load_state_dict(load_checkpoint(checkpoint, buffer=None)["agent"])


class Logs:
    """Offline wandb + TorchRL CSV scalars, and the per-step e_p file (Fig. 8 data)."""

    def __init__(self, cfg, run_dir: Path):
        self.loggers = [CSVLogger(exp_name="metrics", log_dir=str(run_dir))]
        if cfg.wandb:
            os.environ.setdefault("WANDB_SILENT", "true")  # offline: nothing to report
            self.loggers.append(WandbLogger(exp_name=run_dir.name, offline=True,
                                            save_dir=str(run_dir), project="fixrl"))
        self._ep_file = open(run_dir / "fixation_error.csv", "a", newline="")
        self._ep_csv = csv.writer(self._ep_file)
        if self._ep_file.tell() == 0:
            self._ep_csv.writerow(["step", "fixation_error_px"])

    def truncate(self, step: int) -> None:
        """Forget the e_p rows after ``step``: a killed run re-does them on resume."""
        self._ep_file.close()
        path = Path(self._ep_file.name)
        rows = path.read_text().splitlines()
        kept = [rows[0]] + [r for r in rows[1:] if int(r.split(",")[0]) <= step]
        path.write_text("\n".join(kept) + "\n")
        self._ep_file = open(path, "a", newline="")
        self._ep_csv = csv.writer(self._ep_file)

    def fixation_errors(self, first_step: int, errors: np.ndarray) -> None:
        self._ep_csv.writerows((first_step + i, f"{e:.3f}") for i, e in enumerate(errors))
        self._ep_file.flush()

    def scalars(self, metrics: dict[str, float], step: int) -> None:
        for logger in self.loggers:
            for name, value in metrics.items():
                logger.log_scalar(name, value, step=step)

    def close(self) -> None:
        self._ep_file.close()
        for logger in self.loggers:
            if isinstance(logger, WandbLogger):
                logger.experiment.finish()


def collect_and_learn(cfg, env: TransformedEnv, agent: Agent, logs: Logs, run_dir: Path,
                      fingerprint: str) -> bool:
    """Algorithm 1: collect with pi + noise, store inliers, one update per env step.

    Returns False when stopped early by ``cfg.stop_after`` (as if killed)."""
    from tqdm import tqdm

    buffer = make_filtered_buffer(cfg.buffer_size, cfg.batch_size)
    buffer.append_transform(QuantizeGray())
    filt, ckpt = gp_filter(env), run_dir / "checkpoint"
    step = 0
    if cfg.resume and (ckpt / "manifest.json").exists():
        state = load_checkpoint(ckpt, buffer, fingerprint)
        agent.load_state_dict(state["agent"])
        if filt is not None:
            filt.load_state_dict(state["filter"])
        # the collector's first reset replays the episode that followed the checkpoint
        env.base_env.set_generator_state(state["env_rng"])
        step = state["step"]
        logs.truncate(step)
        print(f"resumed {run_dir} at step {step} (buffer {len(buffer)})")
    if step >= cfg.total_steps:
        return True
    collector = Collector(env, agent.explore, frames_per_batch=cfg.frames_per_batch,
                          total_frames=cfg.total_steps - step, device=cfg.device)
    if step:
        # after the collector's construction, which runs the policy once (noise draws)
        set_rng_state(state["rng"])
    bar = tqdm(total=cfg.total_steps, initial=step, disable=not cfg.progress, desc=cfg.reward,
               dynamic_ncols=True)
    t0, window, smoothed = time.time(), [], None
    for batch in collector:
        errors = batch.get(("next", *keys.FIXATION_ERROR_PX)).reshape(-1).numpy()
        logs.fixation_errors(step + 1, errors)
        if filt is None:  # supervised reward: no detection, every transition is kept
            batch.set(("next", keys.INLIER), torch.ones(*batch.shape, 1, dtype=torch.bool))
        buffer.extend(batch.select(*STORED_KEYS, strict=False).reshape(-1))
        n = batch.numel()
        if len(buffer) >= cfg.learning_starts:
            agent.train_mode()
            for _ in range(n):
                window.append(agent.update(buffer.sample()))
            agent.eval_mode()
        collector.update_policy_weights_()
        step += n
        for e in errors:
            smoothed = e if smoothed is None else 0.99 * smoothed + 0.01 * e
        bar.update(n)
        bar.set_postfix(e_p=f"{smoothed:.1f}px", dropped=buffer.n_dropped)
        if step % cfg.log_every < n:
            metrics = _batch_metrics(batch, window, buffer, filt)
            metrics["steps_per_s"] = step / max(time.time() - t0, 1e-9)
            logs.scalars(metrics, step)
            window = []
        if step % cfg.checkpoint_every == 0 or step >= cfg.total_steps:
            state = {"agent": agent.state_dict(), "rng": rng_state(), "step": step,
                     "env_rng": env.base_env.episode_rng_state,
                     "filter": filt.state_dict() if filt is not None else None}
            save_checkpoint(ckpt, state, buffer, fingerprint, step, buffer_size=len(buffer),
                            dropped=int(buffer.n_dropped))
            if cfg.stop_after and step >= cfg.stop_after:
                break
    bar.close()
    collector.shutdown()
    return step >= cfg.total_steps


def buffer_size(checkpoint: Path) -> int:
    """Transitions stored in a checkpoint's replay buffer (from its manifest)."""
    return int(read_manifest(checkpoint)["buffer_size"])


def _batch_metrics(batch, updates, buffer, filt) -> dict[str, float]:
    nxt = batch.get("next")
    metrics = {"fixation_error_px": nxt.get(keys.FIXATION_ERROR_PX).mean().item(),
               "reward": nxt.get(keys.REWARD).mean().item(),
               "transitions_filtered_out": float(buffer.n_dropped),
               "buffer_size": float(len(buffer))}
    for term in (keys.REWARD_LEFT, keys.REWARD_RIGHT, keys.REWARD_VERGENCE):
        if term in nxt.keys():
            metrics[term] = nxt.get(term).mean().item()
    done = nxt.get("done").reshape(-1)
    if done.any() and "episode_reward" in nxt.keys():
        metrics["episode_reward"] = nxt.get("episode_reward").reshape(-1)[done].mean().item()
    for name in ("loss_value", "loss_actor", "q_value"):
        if updates:
            metrics[name] = float(np.mean([u[name] for u in updates]))
    if filt is not None:
        metrics["gp_fitted"] = float(bool(filt.fitted))
    return metrics


def evaluate_and_report(cfg, agent: Agent, run_dir: Path) -> dict:
    """Algorithm 2 on the training and the test objects; Table II row, Fig. 9, GIF."""
    agent.eval_mode()
    results = {}
    for i, object_set in enumerate(("train", "test")):
        env = build_env(cfg, object_set=object_set, seed=cfg.seed + 10_000 + i, training=False)
        results[object_set] = run_test_episodes(env, agent.actor, cfg.eval_episodes,
                                                cfg.episode_steps, desc=f"eval {object_set}",
                                                progress=cfg.progress)
        env.close()
    table = write_eval_report(run_dir / "evaluation", results, label=cfg.reward)
    print((run_dir / "evaluation" / "table.md").read_text())
    if cfg.video_episodes:
        env = build_env(cfg, object_set="test", seed=cfg.seed + 20_000, training=False,
                        detect=cfg.reward != "supervised")
        record_episodes(env, agent.actor, cfg.video_episodes, cfg.episode_steps,
                        run_dir / "evaluation" / "evaluation.gif")
        env.close()
    return table
