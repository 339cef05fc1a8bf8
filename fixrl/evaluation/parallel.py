"""Algorithm 2 of a trained policy on object sets: Table II rows, Fig. 9, per object.

``evaluate_and_report`` runs the greedy policy for ``cfg.eval_episodes`` episodes on
each object set (``"train"``, ``"test"`` or the path of an object-set JSON), writes
``evaluation/`` (per-episode errors, ``table.json``/``table.md``, ``cdf.png``,
``per_object.json``) and renders a few episodes into ``evaluation.gif``.

Each episode has its own env seed (``episode_seeds``), so the episodes can be split
among ``cfg.eval_workers`` processes, each with its own env and a copy of the
policy: the errors are those of the serial run, episode by episode.
"""

from __future__ import annotations

import json
import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from tqdm import tqdm

from fixrl.config.learner import LearnerConfig
from fixrl.evaluation.episodes import (
    episode_seeds,
    per_object_stats,
    run_test_episodes,
    write_eval_report,
)
from fixrl.evaluation.video import record_episodes
from fixrl.training.reward_env import build_env
from fixrl.training.run_folder import PER_OBJECT, RunFolder

EVAL_SEED_OFFSET = 10_000
"""Set i is evaluated from seed ``cfg.seed + EVAL_SEED_OFFSET + i``: episodes that
training never drew."""
CHUNK = 25
"""Episodes per task of a parallel evaluation (the progress bar's grain)."""


def evaluate_and_report(
    cfg: LearnerConfig,
    actor: TensorDictModuleBase,
    run_dir: Path,
    object_sets: Sequence[str] = ("train", "test"),
    detector: dict | None = None,
) -> dict:
    """Algorithm 2 on each object set; its Table II row, Fig. 9 CDF and GIF.
    ``detector``: the run's own detector (``detector_state``), for a policy that
    reads its error maps after it adapted; None: the pretrained one."""
    results, per_object = {}, {}
    episodes = evaluate_policy(
        cfg, actor, object_sets, workers=eval_workers(cfg), detector=detector
    )
    for object_set, (errors, names) in episodes.items():
        label = Path(object_set).stem
        results[label] = errors
        per_object[label] = per_object_stats(errors, names)
    out = RunFolder(run_dir).evaluation
    table = write_eval_report(out, results, label=cfg.reward)
    (out / PER_OBJECT).write_text(json.dumps(per_object, indent=2) + "\n")
    print((out / "table.md").read_text())
    if cfg.video_episodes:
        env = build_env(
            cfg,
            object_set=object_sets[-1],
            seed=cfg.seed + 2 * EVAL_SEED_OFFSET,
            training=False,
            detect=cfg.reward != "supervised",
            detector=detector,
        )
        record_episodes(
            env, actor, cfg.video_episodes, cfg.episode_steps, out / "evaluation.gif"
        )
        env.close()
    return table


def eval_workers(cfg: LearnerConfig) -> int:
    """``cfg.eval_workers``, or one per CPU core when it is 0."""
    return cfg.eval_workers or os.cpu_count() or 1


def evaluate_policy(
    cfg: LearnerConfig,
    actor: TensorDictModuleBase,
    object_sets: Sequence[str],
    *,
    workers: int = 1,
    detector: dict | None = None,
) -> dict[str, tuple[np.ndarray, list[str]]]:
    """Per object set: e_p(t_eps) of each of ``cfg.eval_episodes`` greedy episodes
    and the name of its object, in episode order, whatever ``workers`` is (envs
    with the run's ``detector`` when given)."""
    seeds = {
        s: episode_seeds(cfg.seed + EVAL_SEED_OFFSET + i, cfg.eval_episodes)
        for i, s in enumerate(object_sets)
    }
    if workers <= 1:
        out = {}
        for object_set in object_sets:
            env = build_env(
                cfg, object_set=object_set, seed=0, training=False, detector=detector
            )
            names: list[str] = []
            errors = run_test_episodes(
                env,
                actor,
                cfg.eval_episodes,
                cfg.episode_steps,
                desc=f"eval {Path(object_set).stem}",
                progress=cfg.progress,
                objects=names,
                seeds=seeds[object_set],
            )
            env.close()
            out[object_set] = (errors, names)
        return out
    return _evaluate_in_workers(cfg, actor, seeds, workers, detector)


def _evaluate_in_workers(
    cfg, actor, seeds: dict[str, list[int]], workers: int, detector: dict | None
):
    """Chunks of episodes on a pool of spawned processes (one env per object set in
    each, built on first use; one torch and one render thread per process)."""
    tasks = [
        (object_set, start, all_seeds[start : start + CHUNK])
        for object_set, all_seeds in seeds.items()
        for start in range(0, len(all_seeds), CHUNK)
    ]
    errors = {s: np.empty(len(v)) for s, v in seeds.items()}
    names = {s: [""] * len(v) for s, v in seeds.items()}
    context = multiprocessing.get_context("spawn")  # MuJoCo GL and torch: no fork
    bar = tqdm(
        total=sum(len(v) for v in seeds.values()),
        desc=f"eval ({workers} workers)",
        disable=not cfg.progress,
        leave=False,
    )
    with ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)),
        mp_context=context,
        initializer=_init_worker,
        initargs=(cfg, actor, detector),
    ) as pool:
        futures = {
            pool.submit(_run_chunk, s, chunk): (s, i, chunk) for s, i, chunk in tasks
        }
        for future in as_completed(futures):
            object_set, start, chunk = futures[future]
            chunk_errors, chunk_names = future.result()
            errors[object_set][start : start + len(chunk)] = chunk_errors
            names[object_set][start : start + len(chunk)] = chunk_names
            bar.update(len(chunk))
    bar.close()
    return {s: (errors[s], names[s]) for s in seeds}


_WORKER: dict = {}


def _init_worker(
    cfg: LearnerConfig, actor: TensorDictModuleBase, detector: dict | None
) -> None:
    os.environ["LP_NUM_THREADS"] = "1"  # before the first GL context
    torch.set_num_threads(1)
    _WORKER.update(cfg=cfg, actor=actor, detector=detector, envs={})


def _run_chunk(object_set: str, seeds: list[int]):
    cfg, envs = _WORKER["cfg"], _WORKER["envs"]
    if object_set not in envs:
        envs[object_set] = build_env(
            cfg,
            object_set=object_set,
            seed=0,
            training=False,
            detector=_WORKER["detector"],
        )
    names: list[str] = []
    errors = run_test_episodes(
        envs[object_set],
        _WORKER["actor"],
        len(seeds),
        cfg.episode_steps,
        progress=False,
        objects=names,
        seeds=seeds,
    )
    return errors, names
