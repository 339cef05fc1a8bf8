"""Algorithm 1 (training) + Algorithm 2 (test): DDPG learns binocular fixations.

    python recipes/ddpg_filtered.py                      # the paper's run (filtered)
    python recipes/ddpg_filtered.py --preset quick       # ~10 min demo on 2 CPU cores
    python recipes/ddpg_filtered.py --reward supervised  # eqs. 9-10 instead
    python recipes/ddpg_filtered.py --run-dir runs/x --resume
    python recipes/ddpg_filtered.py --eval-only --checkpoint runs/x/checkpoint \
        --eval-sets train test my_objects.json
    python recipes/ddpg_filtered.py --eval-only --checkpoint policy.pt  # shared

Assembled from TorchRL: the env and its reward transforms in one ``Compose``
(``fixrl.training.reward_env``), a ``Collector`` (or ``AsyncCollector``), the GP
outlier filter (``GPOutlierFilter``) and the filtered ``TensorDictReplayBuffer``,
``DDPGLoss`` with a target for Q only and a hard target update
(``fixrl.ddpg.agent``), ``AdditiveGaussianModule`` exploration, offline wandb
and CSV logs. The options are ``fixrl.config.learner.LearnerConfig``
(``--help``). Everything a run writes lands in its run folder.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import AsyncCollector, Collector
from tqdm import tqdm

from fixrl import keys
from fixrl.config.learner import (
    LearnerConfig,
    parse_learner_args,
    run_dir_of,
    seed_everything,
    validate,
)
from fixrl.config.saved import fingerprint, save_learner_config
from fixrl.ddpg.agent import Agent
from fixrl.ddpg.n_step import NStepReturns
from fixrl.ddpg.replay import QuantizeGray, make_filtered_buffer, stored_keys
from fixrl.evaluation.greedy_curve import GreedyCurve
from fixrl.evaluation.parallel import evaluate_and_report
from fixrl.training.adaptation import BackgroundAdaptation, RepretrainedDetectors
from fixrl.training.logs import Logs, near_fixation_detection
from fixrl.training.policy_file import (
    detector_of,
    export_policy,
    load_policy,
    policy_settings_of,
    with_policy_settings,
)
from fixrl.training.provenance import record_start
from fixrl.training.reward_env import (
    TrainEnvMaker,
    autoencoders_of,
    build_env,
    detector_state,
    make_gp_filter,
)
from fixrl.training.run_folder import RunFolder
from fixrl.training.run_state import RunState


def main(cfg: LearnerConfig) -> dict:
    validate(cfg)
    if cfg.eval_only:  # the policy's network, whatever the command line says
        cfg = with_policy_settings(cfg, policy_settings_of(Path(cfg.checkpoint)))
    torch.set_num_threads(cfg.threads)
    run_dir = run_dir_of(cfg)
    folder = RunFolder(run_dir)
    if not (cfg.resume or cfg.eval_only) and folder.checkpoint.exists():
        raise FileExistsError(
            f"{run_dir} already holds a run with a checkpoint: pass --resume to "
            "continue it, or choose another --run-dir"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    record_start(run_dir)  # commit, versions, command line, cores: one entry a start
    print(json.dumps(dataclasses.asdict(cfg), indent=2))
    if not cfg.eval_only:
        save_learner_config(cfg, folder.config)

    # 1. seeds: Python, NumPy, torch here; each env gets its own seeded generator
    seed_everything(cfg.seed)

    # 2. env + reward transforms (the reward case is a choice of transforms); it
    # gives the action spec and, for a weak reward, loads (or pretrains) the
    # autoencoders once, for the collector's envs
    # (--eval-only needs only the spec: no reward stack, so no autoencoders to load)
    env = build_env(cfg, object_set="train", seed=cfg.seed, training=not cfg.eval_only)
    make_env = TrainEnvMaker(cfg, seed=cfg.seed, autoencoders=autoencoders_of(env))

    # 3. networks, DDPGLoss, target updater, optimizers, exploration noise; seeded
    # again so that a first-use autoencoder pretraining does not shift their streams
    seed_everything(cfg.seed)
    agent = Agent(cfg, env.action_spec)
    env.close()  # the collector builds its own (here or in its worker process)
    if cfg.eval_only:
        load_policy(agent, Path(cfg.checkpoint))
        detector = detector_of(Path(cfg.checkpoint))  # the run's, if it changed
        if cfg.export_policy:
            export_policy(agent, Path(cfg.export_policy), detector)
        return evaluate_and_report(cfg, agent.actor, run_dir, cfg.eval_sets, detector)

    # 4. Algorithm 1
    logs = Logs(run_dir, wandb=cfg.wandb)
    start = time.time()
    finished = train(cfg, make_env, agent, logs, run_dir)
    logs.close()
    if not finished:
        print(
            f"stopped at step {cfg.stop_after} (--stop-after); continue with --resume"
        )
        return {}
    print(f"training done in {time.time() - start:.0f} s")
    # beyond the paper: the run's detector, if it adapted or was re-pretrained
    # (pi's error maps must come from it): the one of its last observation
    detector = detector_of(folder.checkpoint) if changes_detector(cfg) else None
    if cfg.export_policy:
        path = export_policy(agent, Path(cfg.export_policy), detector)
        print(f"policy written to {path}")

    # 5. Algorithm 2: greedy episodes on each object set
    agent.eval_mode()
    return evaluate_and_report(cfg, agent.actor, run_dir, cfg.eval_sets, detector)


def train(
    cfg: LearnerConfig, make_env: TrainEnvMaker, agent: Agent, logs: Logs, run_dir
) -> bool:
    """Algorithm 1: collect with pi + noise, keep the inliers, one update per step.

    Returns False when stopped early by ``cfg.stop_after`` (as if killed)."""
    # T_buf (line 2): inliers only; a round of updates draws frames_per_batch x N_b
    # transitions at once (see below); gray images stored as uint8
    draws = cfg.frames_per_batch * cfg.updates_per_step  # updates per batch
    buffer = make_filtered_buffer(cfg.buffer_size, draws * cfg.batch_size)
    buffer.append_transform(QuantizeGray(cfg.policy_input))
    # the GP outlier filter of lines 3 and 16 (None for the supervised reward)
    gp_filter = make_gp_filter(cfg)
    n_step = NStepReturns(cfg.n_step, cfg.gamma) if cfg.n_step > 1 else None
    folder = RunFolder(run_dir)
    state = RunState(folder.checkpoint, fingerprint(cfg), agent, buffer, gp_filter)
    if cfg.resume and state.restore():  # the latest (or previous) checkpoint
        print(f"resumed {run_dir} at step {state.step} (buffer {len(buffer)})")
    logs.truncate(state.step)  # every CSV back to the checkpoint
    if state.step >= cfg.total_steps:
        return True
    collector, env = make_collector(cfg, make_env, agent, state)
    # beyond the paper: the env's autoencoders adapt to the scene (sync only)
    adaptation = (
        BackgroundAdaptation(cfg, env, gp_filter) if cfg.adapt_background else None
    )
    if adaptation is not None and state.adaptation is not None:
        adaptation.load_state_dict(state.adaptation)
    # or the upper bound: the detector pretrained on each new empty scene (sync only)
    repretrained = (
        RepretrainedDetectors(cfg, env, version=env.base_env.scene_state()["version"])
        if cfg.repretrain_on_change
        else None
    )
    state.restore_rng()  # after the collector's construction (it runs the policy)

    bar = tqdm(
        total=cfg.total_steps,
        initial=state.step,
        disable=not cfg.progress,
        desc=f"{cfg.reward} ({cfg.collector})",
        dynamic_ncols=True,
    )
    greedy = GreedyCurve(cfg)  # the greedy learning curve, beside training's
    t0, first_step, updates, smoothed = time.time(), state.step, [], None
    scene_version = None  # beyond the paper: the scene changes (--scene-changes)
    adapted: dict[str, float] = {}  # and the adaptive background's last metrics
    pending_detector = None  # the detector of the next observation, at a checkpoint
    for batch in collector:  # lines 5-10: frames_per_batch steps of pi + noise
        n = batch.numel()
        # beyond the paper: a detector that changes is checkpointed as it made the
        # collector's next observation (before this batch's updates and swaps), so
        # that a resumed env starts from the same error maps
        if changes_detector(cfg) and checkpoint_due(cfg, state.step + n):
            pending_detector = detector_state(env)
        errors = batch.get(("next", *keys.FIXATION_ERROR_PX)).reshape(-1).numpy()
        logs.fixation_errors(state.step + 1, errors)
        if cfg.scene_changes:  # say when the scene changed, in the log and CSVs
            version = int(batch.get(("next", *keys.SCENE_VERSION)).max())
            if scene_version is not None and version != scene_version:
                tqdm.write(f"[scene] version {version} from step <= {state.step + n}")
            scene_version = version
            if repretrained is not None and repretrained.show(version):
                tqdm.write(f"[scene] the detector of scene version {version}")
        if adaptation is not None:  # drift, then updates of the env's autoencoders
            adapted = {**adapted, **adaptation(batch)}
        # beyond the paper: no learning from a detector the scene has left
        learn = adaptation is None or not adaptation.paused

        # line 3 (cond): t < N_gp, or |Delta Det - f(||Delta q||)| < th
        if gp_filter is None:  # supervised reward: every transition is kept
            inlier = torch.ones(*batch.shape, 1, dtype=torch.bool)
            batch.set(("next", keys.INLIER), inlier)
        else:
            gp_filter(batch)
        # lines 11-13: store the transitions that pass (the buffer drops the rest),
        # as n-step transitions when asked (beyond the paper)
        stored = batch.select(*stored_keys(cfg.policy_input), strict=False)
        stored = stored.reshape(-1)
        stored = n_step(stored) if n_step is not None else stored
        if learn:
            buffer.extend(stored)
        # line 16: train the GP on the first N_gp transitions
        if gp_filter is not None and gp_filter.fit_due:
            gp_filter.fit()

        # lines 14-15: one DDPG update per env step (beyond the paper:
        # updates_per_step), on N_b transitions each; one draw of n x N_b split in n
        # batches (uniform with replacement: the same distribution as n draws, at
        # one draw's cost)
        if learn and len(buffer) >= cfg.learning_starts:
            agent.train_mode()
            draw = (
                buffer.sample()
                if n == cfg.frames_per_batch
                else buffer.sample(n * cfg.updates_per_step * cfg.batch_size)
            )
            for sample in draw.split(cfg.batch_size):
                updates.append(agent.update(sample))
            agent.eval_mode()
        agent.step_noise(n)  # the exploration schedule (constant: the paper's)
        collector.update_policy_weights_()
        state.step += n

        # log: a progress bar, metric rows every log_every steps
        for e in errors:
            smoothed = e if smoothed is None else 0.99 * smoothed + 0.01 * e
        bar.update(n)
        bar.set_postfix(e_p=f"{smoothed:.1f}px", dropped=buffer.n_dropped)
        if state.step % cfg.log_every < n:
            metrics = batch_metrics(batch, updates, buffer, gp_filter)
            # this process's rate: a resumed run's earlier steps took other time
            elapsed = max(time.time() - t0, 1e-9)
            metrics["steps_per_s"] = (state.step - first_step) / elapsed
            metrics["exploration_std"] = agent.exploration_std
            if cfg.lr_end_factor != 1.0:  # beyond the paper: decaying rates
                metrics["critic_lr"], metrics["actor_lr"] = agent.learning_rates
            if cfg.scene_changes:
                metrics["scene_version"] = float(scene_version)
            metrics.update(adapted)
            logs.scalars(metrics, state.step)
            updates = []
        if greedy.due(state.step, n):  # restores the RNG streams it touches
            detector = detector_state(env) if changes_detector(cfg) else None
            logs.scalars(greedy(agent.actor, state.step, detector), state.step)

        # checkpoint (and this run's Fig. 8) every checkpoint_every steps
        if checkpoint_due(cfg, state.step):
            state.save(
                env_rng=env.base_env.episode_rng_state if env is not None else None,
                env_scene=env.base_env.episode_scene_state if env is not None else None,
                adaptation=adaptation.state_dict() if adaptation is not None else None,
                detector=pending_detector if changes_detector(cfg) else None,
            )
            logs.learning_curve(cfg.episode_steps, title=run_dir.name)
            if cfg.stop_after and state.step >= cfg.stop_after:
                break
    bar.close()
    greedy.close()
    if adaptation is not None:
        adaptation.close()
    collector.shutdown()
    if env is not None:
        env.close()
    return state.step >= cfg.total_steps


def checkpoint_due(cfg: LearnerConfig, step: int) -> bool:
    """Whether the run writes a checkpoint once it has taken ``step`` env steps."""
    return step % cfg.checkpoint_every == 0 or step >= cfg.total_steps


def changes_detector(cfg: LearnerConfig) -> bool:
    """Whether the training env's detector changes during the run (a synchronous
    one, in this process): its state is checkpointed and handed to evaluations."""
    return cfg.adapt_background or cfg.repretrain_on_change


def make_collector(
    cfg: LearnerConfig, make_env: TrainEnvMaker, agent: Agent, state: RunState
):
    """The TorchRL collector of ``cfg.collector`` (and its env when it is local).

    'sync': env step then updates in this process, bitwise reproducible also across
    a resume (the env's episode generator is checkpointed). 'async': the worker
    renders and runs the reward transforms while this process learns; its env and
    noise are seeded from the step (not checkpointed), and batches race the weight
    updates, so async runs are not bitwise reproducible."""
    frames = dict(
        frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_steps - state.step,
        # beyond the paper: uniform actions first (the steps left of them on resume)
        init_random_frames=max(0, cfg.random_steps - state.step),
    )
    if cfg.collector == "sync":
        # replay the episodes after the checkpoint, in the scenes they had
        make_env = dataclasses.replace(
            make_env,
            generator_state=state.env_rng,
            scene_state=state.env_scene,
            detector=state.detector,
            start_step=state.step,
        )
        env = make_env()
        return Collector(env, agent.explore, device=cfg.device, **frames), env
    collector = AsyncCollector(
        dataclasses.replace(make_env, render_threads=1, start_step=state.step),
        agent.explore,
        num_threads=cfg.threads,
        device="cpu" if cfg.device == "cpu" else None,
        **frames,
    )
    collector.set_seed(cfg.seed + state.step)
    return collector, None


def batch_metrics(
    batch: TensorDictBase, updates: list[dict], buffer, gp_filter
) -> dict[str, float]:
    """The metric row of a log step: e_p, reward terms, losses, buffer, filter."""
    nxt = batch.get("next")
    metrics = {
        "fixation_error_px": nxt.get(keys.FIXATION_ERROR_PX).mean().item(),
        "reward": nxt.get(keys.REWARD).mean().item(),
        "transitions_filtered_out": float(buffer.n_dropped),
        "buffer_size": float(len(buffer)),
    }
    for term in (keys.REWARD_LEFT, keys.REWARD_RIGHT, keys.REWARD_VERGENCE):
        if term in nxt.keys():
            metrics[term] = nxt.get(term).mean().item()
    done = nxt.get("done").reshape(-1)
    if done.any() and "episode_reward" in nxt.keys():
        metrics["episode_reward"] = (
            nxt.get("episode_reward").reshape(-1)[done].mean().item()
        )
    # the detector near fixation, against the truth (the reward never reads it)
    metrics.update(near_fixation_detection(nxt))
    for name in ("loss_value", "loss_actor", "q_value"):
        if updates:
            metrics[name] = float(np.mean([u[name] for u in updates]))
    if gp_filter is not None:
        metrics["gp_fitted"] = float(bool(gp_filter.fitted))
        if int(gp_filter.n_impulses):  # known impulses (--impulse-rate): the score
            precision, recall = gp_filter.precision_recall()
            metrics["filter_precision"], metrics["filter_recall"] = precision, recall
    return metrics


if __name__ == "__main__":
    main(parse_learner_args(description=__doc__))
