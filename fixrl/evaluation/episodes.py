"""Evaluation of a policy: Algorithm 2, Table II statistics and the CDF of Fig. 9."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from tqdm import tqdm

from fixrl import keys
from fixrl.training.run_folder import TABLE, errors_file


@torch.no_grad()
def run_test_episodes(
    env: EnvBase,
    policy: TensorDictModuleBase,
    n_episodes: int,
    max_steps: int,
    *,
    desc: str = "eval",
    progress: bool = True,
    objects: list[str] | None = None,
    seeds: Sequence[int] | None = None,
) -> np.ndarray:
    """Algorithm 2: ``n_episodes`` episodes of ``max_steps`` = N_eps greedy steps,
    each from s_0 with a new random object; returns e_p(t_eps) (eq. 11) per episode.

    If ``objects`` is a list, the name of each episode's object is appended to it.
    ``seeds``: the env is seeded with ``seeds[i]`` before episode i, so that an
    episode does not depend on those before it (``episode_seeds``: the same episodes
    in one process or split among several)."""
    if seeds is not None and len(seeds) != n_episodes:
        raise ValueError(f"{len(seeds)} seeds for {n_episodes} episodes")
    errors = np.empty(n_episodes)
    sim = getattr(getattr(env, "base_env", env), "sim", None)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for i in tqdm(range(n_episodes), desc=desc, disable=not progress, leave=False):
            if seeds is not None:
                env.set_seed(int(seeds[i]), static_seed=True)
            rollout = env.rollout(max_steps, policy, break_when_any_done=True)
            errors[i] = float(rollout[-1].get(("next", *keys.FIXATION_ERROR_PX)))
            if objects is not None and sim is not None:
                objects.append(sim.objects[sim.object_index].name)
    return errors


def episode_seeds(seed: int, n_episodes: int) -> list[int]:
    """One independent env seed per evaluation episode, from a set's seed."""
    children = np.random.SeedSequence(seed).spawn(n_episodes)
    return [int(c.generate_state(1, np.uint32)[0]) for c in children]


def per_object_stats(errors: Sequence[float], objects: Sequence[str]) -> dict:
    """Table II statistics of e_p per object (which objects the policy misses)."""
    e, names = np.asarray(errors, dtype=float), np.asarray(objects)
    return {name: fixation_stats(e[names == name]) for name in sorted(set(objects))}


def fixation_stats(errors: Sequence[float]) -> dict[str, float]:
    """Table II row: mean, median and std of e_p (population std, as NumPy)."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        raise ValueError("fixation_stats needs at least one fixation error")
    return {
        "mean": float(e.mean()),
        "median": float(np.median(e)),
        "std": float(e.std()),
        "n": int(e.size),
    }


def error_cdf(errors: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 9: sorted e_p and P(e_p^D < e_p) in percent (monotone, ends at 100)."""
    e = np.sort(np.asarray(errors, dtype=float))
    return e, 100.0 * np.arange(1, e.size + 1) / e.size


def write_eval_report(
    out_dir: Path, results: dict[str, np.ndarray], label: str
) -> dict:
    """Save per-episode errors (CSV), the Table II row (JSON, markdown), CDF (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    table = {name: fixation_stats(err) for name, err in results.items()}
    for name, err in results.items():
        np.savetxt(
            out_dir / errors_file(name), err, header="fixation_error_px", comments=""
        )
    (out_dir / TABLE).write_text(json.dumps(table, indent=2) + "\n")
    lines = [
        f"| statistic (px) | {' | '.join(f'{n} set' for n in table)} |",
        "|---|" + "---|" * len(table),
    ]
    for stat in ("mean", "median", "std"):
        lines.append(
            f"| {stat}(e_p) | "
            + " | ".join(f"{table[n][stat]:.2f}" for n in table)
            + " |"
        )
    lines.append("| episodes | " + " | ".join(str(table[n]["n"]) for n in table) + " |")
    (out_dir / "table.md").write_text(
        f"Table II row ({label})\n\n" + "\n".join(lines) + "\n"
    )
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, err in results.items():
        x, pct = error_cdf(err)
        ax.plot(x, pct, label=f"{name} set")
    ax.set_xlabel("fixation error e_p (px)")
    ax.set_ylabel("P(e_p^D < e_p) (%)")
    ax.set_title(f"Fig. 9: CDF of the final fixation error ({label})")
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "cdf.png", dpi=120)
    plt.close(fig)
    return table
