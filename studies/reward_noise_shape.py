"""What the detection noise does to the expected reward (the controlled study).

    python studies/reward_noise_shape.py
        [--stream docs/results/filter_report/stream/stream.npz]
        [--rates 0.015 0.03 0.1 0.3] [--bins 10] [--seed 0]
        [--out docs/results/impulse_study/reward_shape]

A critic fitted by least squares learns the *expected* reward of each state-action
pair, so a reward noise hurts the greedy policy through E[r~ | r], the expected noisy
reward (eq. 7 on the detection) given the exact one (eq. 9 on the true projection),
and only through the variance otherwise. This script measures that function per
camera-state on the detector's committed exploration stream (the states of
``studies/detection_noise.py``, the paper's gray detector) for two noises:

- ``detector``: the stream's own detections, at the states that end a transition after
  the filter's fit (``make_gp_filter`` of the default ``LearnerConfig``, fitted on the
  stream's first N_gp transitions; a transition is read by its reward at t+1);
- ``detector_filtered``: the same, on the transitions the filter keeps;
- ``impulse<pct>``: the same states' true projections corrupted by the learner's
  ``ImpulseNoise`` (isolated impulses at each ``--rate``: a uniform point of the image).

An isolated impulse does not depend on the state, so E[r~ | r] = (1 - rho) r + rho
E[r_imp] (E[r_imp] = the mean reward of a uniform point): an affine map with a positive
slope, the same for every object. It keeps the order of every pair of actions, so the
greedy policy of the expected reward is the policy of the exact one, and a filter that
drops a share R of the impulses only moves the slope from 1 - rho to
1 - rho (1 - R) / (1 - rho R). The detector's noise depends on the state: its slope is
read per object. Per source and object the script writes the least-squares slope and
intercept of r~ on r, Spearman's correlation of r~ with r, the noise's standard
deviation std(r~ - r) and the binned curve; ``reward_shape.json`` and
``reward_shape.png`` go into ``--out``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from fixrl import keys  # noqa: E402
from fixrl.cli import parse  # noqa: E402
from fixrl.config.learner import LearnerConfig  # noqa: E402
from fixrl.constants import FULL_IMAGE_SIZE  # noqa: E402
from fixrl.experiments.detection_stats import spearman  # noqa: E402
from fixrl.options import NON_EMPTY, NonNegativeInt, Range  # noqa: E402
from fixrl.training.reward_env import make_gp_filter  # noqa: E402
from fixrl.transforms.detection_change import CAMERA_JOINTS, DetectionChange  # noqa: E402
from fixrl.transforms.impulse_noise import ImpulseNoise  # noqa: E402
from fixrl.transforms.reward import FixationReward  # noqa: E402

DEFAULT_STREAM = "docs/results/filter_report/stream/stream.npz"


def rewards(positions: np.ndarray) -> np.ndarray:
    """(n, C, 2) positions -> (n, C) per-camera rewards of eq. 7 (FixationReward)."""
    reward = FixationReward()
    pos = torch.as_tensor(positions, dtype=torch.float32)
    td = TensorDict(
        {keys.DETECTION_LEFT: pos[:, 0], keys.DETECTION_RIGHT: pos[:, 1]},
        batch_size=[len(pos)],
    )
    left, right = reward.terms(td)
    return torch.cat([left, right], dim=-1).numpy()


def with_impulses(projection: np.ndarray, rate: float, seed: int) -> np.ndarray:
    """The true projections with ``ImpulseNoise``'s isolated impulses at ``rate``
    (each state one step of the transform, all states drawn at once)."""
    noise = ImpulseNoise(rate=rate, seed=seed)
    proj = torch.as_tensor(projection, dtype=torch.float32)
    td = TensorDict(
        {keys.PROJECTION_LEFT: proj[:, 0], keys.PROJECTION_RIGHT: proj[:, 1]},
        batch_size=[len(proj)],
    )
    out = noise._step(td, td.clone())
    return np.stack(
        [out[keys.DETECTION_LEFT].numpy(), out[keys.DETECTION_RIGHT].numpy()], axis=1
    )


def kept_by_filter(stream: dict) -> tuple[np.ndarray, np.ndarray]:
    """(s_{t+1} indices of the transitions scored after the fit, which of them the
    learner's filter keeps)."""
    from filter_report import transitions  # this folder's stream -> transitions

    cfg = LearnerConfig(reward="filtered")
    td, _, after = transitions(stream)
    if len(td) <= cfg.n_gp:
        raise SystemExit(
            f"the stream has {len(td)} transitions, need more than n_gp={cfg.n_gp}"
        )
    per_camera = CAMERA_JOINTS if cfg.filter_per_camera else None
    make_gp_filter(cfg, auto_fit=True)(DetectionChange(camera_joints=per_camera)(td))
    kept = td["next", keys.INLIER].squeeze(-1).numpy()
    return after[cfg.n_gp :], kept[cfg.n_gp :]


def uniform_point_reward(samples: int = 200_000, seed: int = 0) -> float:
    """E[r_imp]: the mean reward of a uniformly random point of the frame."""
    g = np.random.default_rng(seed)
    points = g.uniform(0, FULL_IMAGE_SIZE, size=(samples, 2, 2))
    return float(rewards(points).mean())


def shape(r: np.ndarray, noisy: np.ndarray, edges: np.ndarray) -> dict:
    """Least-squares line, rank correlation, noise spread and binned E[r~ | r]."""
    slope, intercept = np.polyfit(r, noisy, 1)
    which = np.clip(np.digitize(r, edges) - 1, 0, len(edges) - 2)
    binned = [
        float(noisy[which == b].mean()) if (which == b).sum() >= 5 else None
        for b in range(len(edges) - 1)
    ]
    return {
        "n": int(r.size),
        "slope": float(slope),
        "intercept": float(intercept),
        "spearman": spearman(r, noisy),
        "noise_std": float((noisy - r).std()),
        "binned_mean": binned,
    }


def study(stream: dict, rates: list[float], bins: int, seed: int) -> dict:
    truth = rewards(stream["projection"])
    sources = {"detector": rewards(stream["detection"])}
    for rate in rates:
        sources[f"impulse{rate * 100:g}"] = rewards(
            with_impulses(stream["projection"], rate, seed)
        )
    seen = stream["in_view"]  # camera-states where the object projects in the image
    edges = np.linspace(-1.0, 1.0, bins + 1)
    names = [str(n) for n in stream["object_names"]]
    object_of = np.repeat(stream["object"][:, None], 2, axis=1)
    out = {"bin_edges": edges.tolist(), "uniform_point_reward": uniform_point_reward()}
    after, kept = kept_by_filter(stream)
    out["filter"] = {"scored": int(kept.size), "kept": int(kept.sum())}
    everywhere = np.ones(len(truth), dtype=bool)
    scored_states, kept_states = np.zeros_like(everywhere), np.zeros_like(everywhere)
    scored_states[after] = True  # each state ends at most one transition
    kept_states[after[kept]] = True
    scored = [("detector", sources["detector"], scored_states)]
    scored.append(("detector_filtered", sources["detector"], kept_states))
    scored += [
        (name, r, everywhere) for name, r in sources.items() if name != "detector"
    ]
    out["sources"] = {}
    for source, noisy, rows in scored:
        base = seen & rows[:, None]
        per_object = {
            name: shape(truth[mask], noisy[mask], edges)
            for k, name in enumerate(names)
            if (mask := base & (object_of == k)).sum() >= 20
        }
        out["sources"][source] = {
            "all": shape(truth[base], noisy[base], edges),
            "per_object": per_object,
        }
    for rate in rates:
        out["sources"][f"impulse{rate * 100:g}"]["predicted_slope"] = 1.0 - rate
    return out


def plot(result: dict, path: Path) -> None:
    """E[r~ | r]: impulses at each rate; the detector per object, unfiltered and on
    the transitions the filter keeps."""
    edges = np.asarray(result["bin_edges"])
    centres = (edges[1:] + edges[:-1]) / 2
    sources = result["sources"]
    panels = [
        (
            "isolated impulses on the true projection",
            {k: v["all"] for k, v in sources.items() if k.startswith("impulse")},
        ),
        ("the gray detector, per object", sources["detector"]["per_object"]),
        (
            "the same, transitions the filter keeps",
            sources["detector_filtered"]["per_object"],
        ),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(17, 5), sharey=True)
    for axis, (title, curves) in zip(axes, panels, strict=True):
        for name, entry in curves.items():
            y = [np.nan if v is None else v for v in entry["binned_mean"]]
            axis.plot(centres, y, marker=".", label=f"{name} ({entry['slope']:.2f})")
        axis.plot([-1, 1], [-1, 1], "k--", lw=0.8, label="r~ = r")
        axis.set(title=title, xlabel="exact reward r (eq. 9, per camera)")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7, title="source (slope)", title_fontsize=7)
    axes[0].set_ylabel("mean noisy reward r~ (eq. 7) in the bin of r")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


Rate = Annotated[float, Range(0, 1, high_open=True)]


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/reward_noise_shape.py``."""

    stream: str = DEFAULT_STREAM
    """The detector's exploration stream (studies/detection_noise.py)."""
    rates: Annotated[tuple[Rate, ...], NON_EMPTY] = (0.015, 0.03, 0.1, 0.3)
    """Rates of the isolated impulses, in [0, 1)."""
    bins: Annotated[int, Range(2)] = 10
    """Bins of the exact reward r over [-1, 1]."""
    seed: NonNegativeInt = 0
    """Seed of the impulses."""
    out: str = "docs/results/impulse_study/reward_shape"
    """Folder of reward_shape.json and .png."""


def main() -> None:
    args = parse(Options, description=__doc__.split("\n\n")[0])
    path = Path(args.stream)
    if not path.is_file():
        raise SystemExit(
            f"no stream at {path}: pass --stream, or make one with "
            "python studies/filter_report.py --generate"
        )
    stream = dict(np.load(path))
    result = {
        "stream": str(path),
        "seed": args.seed,
        **study(stream, args.rates, args.bins, args.seed),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "reward_shape.json").write_text(json.dumps(result, indent=2))
    plot(result, out / "reward_shape.png")
    for source, entry in result["sources"].items():
        a = entry["all"]
        predicted = entry.get("predicted_slope")
        predicted = "" if predicted is None else f" (predicted {predicted:.3f})"
        print(
            f"{source:>17}: slope {a['slope']:.3f}{predicted}, spearman "
            f"{a['spearman']:.3f}, noise std {a['noise_std']:.3f}"
        )
    filtered = result["sources"]["detector_filtered"]["per_object"]
    for name, entry in result["sources"]["detector"]["per_object"].items():
        after = filtered.get(name, {}).get("slope", float("nan"))
        print(
            f"  detector {name:>16}: slope {entry['slope']:.2f}, spearman "
            f"{entry['spearman']:.2f}; kept by the filter: slope {after:.2f}"
        )


if __name__ == "__main__":
    main()
