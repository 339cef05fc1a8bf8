"""Algorithm 1's loop and Algorithm 2's report for ``ddpg_filtered.py``.

Kept beside the recipe: the collector, the filtered buffer, checkpoints and the
evaluation are the recipe's choice of TorchRL components.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch
from ddpg_parts import OBS_KEYS, Agent, TrainEnvMaker, build_env, make_gp_filter
from torchrl.collectors import AsyncCollector, Collector

from fixrl import keys
from fixrl.training.checkpoint import (
    read_manifest,
    resume_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from fixrl.training.evaluation import (
    per_object_stats,
    run_test_episodes,
    write_eval_report,
)
from fixrl.training.logs import Logs
from fixrl.training.replay import (
    QuantizeGray,
    check_quantized_storage,
    make_filtered_buffer,
)
from fixrl.training.video import record_episodes

# what a transition keeps in the buffer (the pixels and the truth stay out)
STORED_KEYS = (
    *OBS_KEYS,
    keys.ACTION,
    ("next", keys.GRAY_LEFT),
    ("next", keys.GRAY_RIGHT),
    ("next", keys.JOINTS),
    ("next", keys.REWARD),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
    ("next", keys.INLIER),
)


def collect_and_learn(
    cfg,
    make_env: TrainEnvMaker,
    agent: Agent,
    logs: Logs,
    run_dir: Path,
    fingerprint: str,
) -> bool:
    """Algorithm 1: collect with pi + noise, store inliers, one update per env step.

    ``cfg.collector``: 'async' renders and runs the reward transforms in a worker
    process (TorchRL's ``AsyncCollector``) while this process learns; 'sync' does
    both here, one after the other (bitwise reproducible, also across a resume).
    The GP filter runs here on every collected batch, before the buffer.

    Returns False when stopped early by ``cfg.stop_after`` (as if killed)."""
    from tqdm import tqdm

    # a round of updates draws frames_per_batch x N_b transitions at once (see below)
    buffer = make_filtered_buffer(
        cfg.buffer_size, cfg.frames_per_batch * cfg.batch_size
    )
    buffer.append_transform(QuantizeGray())
    filt, ckpt = make_gp_filter(cfg), run_dir / "checkpoint"
    step, state = 0, None
    # the latest checkpoint, or the previous one if the latest is corrupt (a warning)
    if cfg.resume and (state := resume_checkpoint(ckpt, buffer, fingerprint)):
        check_quantized_storage(buffer, ckpt)
        agent.load_state_dict(state["agent"])
        if filt is not None:
            filt.load_state_dict(state["filter"])
        step = state["step"]
        print(f"resumed {run_dir} at step {step} (buffer {len(buffer)})")
    logs.truncate(step)  # every CSV back to the checkpoint (a kill logged beyond it)
    if step >= cfg.total_steps:
        return True
    collector, env = _collector(cfg, make_env, agent, step, state)
    if step:
        # after the collector's construction, which runs the policy once (noise draws)
        set_rng_state(state["rng"])
    bar = tqdm(
        total=cfg.total_steps,
        initial=step,
        disable=not cfg.progress,
        desc=f"{cfg.reward} ({cfg.collector})",
        dynamic_ncols=True,
    )
    t0, first_step, window, smoothed = time.time(), step, [], None
    for batch in collector:
        errors = batch.get(("next", *keys.FIXATION_ERROR_PX)).reshape(-1).numpy()
        logs.fixation_errors(step + 1, errors)
        if filt is None:  # supervised reward: no detection, every transition is kept
            batch.set(
                ("next", keys.INLIER), torch.ones(*batch.shape, 1, dtype=torch.bool)
            )
        else:  # Algorithm 1, line 3 (and the GP fit of line 16 when it is due)
            filt(batch)
        buffer.extend(batch.select(*STORED_KEYS, strict=False).reshape(-1))
        n = batch.numel()
        if len(buffer) >= cfg.learning_starts:
            # one draw of n x N_b transitions split into n batches: uniform with
            # replacement, so the same distribution as n draws, at one draw's cost
            agent.train_mode()
            draw = (
                buffer.sample()
                if n == cfg.frames_per_batch
                else buffer.sample(n * cfg.batch_size)
            )
            for sample in draw.split(cfg.batch_size):
                window.append(agent.update(sample))
            agent.eval_mode()
        collector.update_policy_weights_()
        step += n
        for e in errors:
            smoothed = e if smoothed is None else 0.99 * smoothed + 0.01 * e
        bar.update(n)
        bar.set_postfix(e_p=f"{smoothed:.1f}px", dropped=buffer.n_dropped)
        if step % cfg.log_every < n:
            metrics = _batch_metrics(batch, window, buffer, filt)
            # this process's rate: a resumed run's earlier steps took other time
            metrics["steps_per_s"] = (step - first_step) / max(time.time() - t0, 1e-9)
            logs.scalars(metrics, step)
            window = []
        if step % cfg.checkpoint_every == 0 or step >= cfg.total_steps:
            state = {
                "agent": agent.state_dict(),
                "rng": rng_state(),
                "step": step,
                # the episode generator of a synchronous run's env (async: in the
                # worker; a resume reseeds it from the step instead)
                "env_rng": env.base_env.episode_rng_state if env is not None else None,
                "filter": filt.state_dict() if filt is not None else None,
            }
            save_checkpoint(
                ckpt,
                state,
                buffer,
                fingerprint,
                step,
                buffer_size=len(buffer),
                dropped=int(buffer.n_dropped),
            )
            logs.learning_curve(cfg.episode_steps, title=run_dir.name)  # Fig. 8
            if cfg.stop_after and step >= cfg.stop_after:
                break
    bar.close()
    collector.shutdown()
    if env is not None:
        env.close()
    return step >= cfg.total_steps


def _collector(cfg, make_env: TrainEnvMaker, agent: Agent, step: int, state):
    """The TorchRL collector of ``cfg.collector`` (and the env when it is local)."""
    frames = dict(
        frames_per_batch=cfg.frames_per_batch, total_frames=cfg.total_steps - step
    )
    if cfg.collector == "sync":
        if state is not None:  # replay the episodes that followed the checkpoint
            make_env = dataclasses.replace(make_env, generator_state=state["env_rng"])
        env = make_env()
        return Collector(env, agent.explore, device=cfg.device, **frames), env
    # async: the worker builds its own env and exploration noise; both are seeded
    # from the step (the worker's generators are not checkpointed: a resumed run
    # draws a fresh stream, and batches race the weight updates, so async runs are
    # not bitwise reproducible)
    collector = AsyncCollector(
        dataclasses.replace(make_env, render_threads=1),
        agent.explore,
        num_threads=cfg.threads,
        device="cpu" if cfg.device == "cpu" else None,
        **frames,
    )
    collector.set_seed(cfg.seed + step)
    return collector, None


def buffer_size(checkpoint: Path) -> int:
    """Transitions stored in a checkpoint's replay buffer (from its manifest)."""
    return int(read_manifest(checkpoint)["buffer_size"])


def _batch_metrics(batch, updates, buffer, filt) -> dict[str, float]:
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
    for name in ("loss_value", "loss_actor", "q_value"):
        if updates:
            metrics[name] = float(np.mean([u[name] for u in updates]))
    if filt is not None:
        metrics["gp_fitted"] = float(bool(filt.fitted))
    return metrics


def evaluate_and_report(cfg, agent: Agent, run_dir: Path) -> dict:
    """Algorithm 2 on the training and the test objects; Table II row, Fig. 9, GIF."""
    agent.eval_mode()
    results, per_object = {}, {}
    for i, object_set in enumerate(("train", "test")):
        env = build_env(
            cfg, object_set=object_set, seed=cfg.seed + 10_000 + i, training=False
        )
        names: list[str] = []
        results[object_set] = run_test_episodes(
            env,
            agent.actor,
            cfg.eval_episodes,
            cfg.episode_steps,
            desc=f"eval {object_set}",
            progress=cfg.progress,
            objects=names,
        )
        per_object[object_set] = per_object_stats(results[object_set], names)
        env.close()
    table = write_eval_report(run_dir / "evaluation", results, label=cfg.reward)
    (run_dir / "evaluation" / "per_object.json").write_text(
        json.dumps(per_object, indent=2) + "\n"
    )
    print((run_dir / "evaluation" / "table.md").read_text())
    if cfg.video_episodes:
        env = build_env(
            cfg,
            object_set="test",
            seed=cfg.seed + 20_000,
            training=False,
            detect=cfg.reward != "supervised",
        )
        record_episodes(
            env,
            agent.actor,
            cfg.video_episodes,
            cfg.episode_steps,
            run_dir / "evaluation" / "evaluation.gif",
        )
        env.close()
    return table
