"""Detection-noise study (Fig. 6): random exploration on the training set, detection
error ||P_O^c - P_pr^c|| against the exact projection, its histogram, impulse rate.

    python studies/detection_noise.py [--episodes 40] [--seed 0] \
        [--refine-steps 3] [--out runs/detection_noise]

Writes into ``--out``: ``error_over_time.png``, ``error_histogram.png``,
``summary.json`` (median/mean/p90 error, impulse rate, per camera and per object,
over the camera-states with the object in view) and ``stream.npz``, the raw stream,
one row per visited state (reset states included), T rows:

    detection (T, 2, 2)  [left/right, (u, v)] in the 200 x 200 frame
    projection (T, 2, 2) exact projections, same layout (NaN behind a camera)
    in_view (T, 2) bool, joints (T, 3) q = (J1, J2, J3) rad, action (T, 3) the Delta q
    that led to the state (NaN at reset), episode (T,), step (T,) 0 at reset,
    object (T,) index into the set; object_names (K,) str.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import Compose, TransformedEnv  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from fixrl import keys  # noqa: E402
from fixrl.cli import parse  # noqa: E402
from fixrl.envs import StereoFixationEnv  # noqa: E402
from fixrl.experiments.detection_stats import IMPULSE_PX, error_stats  # noqa: E402
from fixrl.options import NonNegativeInt, PositiveFloat, PositiveInt  # noqa: E402
from fixrl.pretrain import load_detector  # noqa: E402
from fixrl.transforms import DownsampleGray  # noqa: E402
from fixrl.transforms.anomaly import REFINE_BANDWIDTH, REFINE_STEPS  # noqa: E402

CAMS = (
    (keys.DETECTION_LEFT, keys.PROJECTION_LEFT, keys.IN_VIEW_LEFT),
    (keys.DETECTION_RIGHT, keys.PROJECTION_RIGHT, keys.IN_VIEW_RIGHT),
)


def explore(env: TransformedEnv, episodes: int, steps: int) -> dict[str, np.ndarray]:
    """Uniformly random actions, ``episodes`` x ``steps``; the visited states."""
    rows = {
        k: []
        for k in (
            "detection",
            "projection",
            "in_view",
            "joints",
            "action",
            "episode",
            "step",
            "object",
        )
    }

    def record(td, action, episode, step):
        rows["detection"].append([td[d].numpy() for d, _, _ in CAMS])
        rows["projection"].append([td[p].numpy() for _, p, _ in CAMS])
        rows["in_view"].append([bool(td[v]) for _, _, v in CAMS])
        rows["joints"].append(td[keys.JOINTS].numpy())
        rows["action"].append(action)
        rows["episode"].append(episode)
        rows["step"].append(step)
        rows["object"].append(env.base_env.sim.object_index)

    for episode in tqdm(range(episodes), desc="random exploration", unit="episode"):
        td = env.reset()
        record(td, np.full(3, np.nan), episode, 0)
        for step in range(1, steps + 1):
            td = env.rand_step(td)
            record(td["next"], td[keys.ACTION].numpy(), episode, step)
            td = td["next"]
    return {k: np.asarray(v) for k, v in rows.items()}


def summarise(stream: dict[str, np.ndarray], names: list[str]) -> dict:
    """Error statistics over the camera-states with the object in view."""
    err = np.linalg.norm(stream["detection"] - stream["projection"], axis=-1)  # (T, 2)
    seen = stream["in_view"]

    out = {
        "all": error_stats(err[seen]),
        "left": error_stats(err[:, 0][seen[:, 0]]),
        "right": error_stats(err[:, 1][seen[:, 1]]),
        "both_in_view_states": int(seen.all(1).sum()),
        "states": int(len(err)),
        "impulse_threshold_px": IMPULSE_PX,
        "per_object": {},
    }
    for k, name in enumerate(names):
        mask = seen & (stream["object"] == k)[:, None]
        out["per_object"][name] = error_stats(err[mask])
    return out


def plot(stream: dict[str, np.ndarray], out: Path, window: int = 400) -> None:
    """Fig. 6-like error over time (first ``window`` states) and the error histogram."""
    err = np.linalg.norm(stream["detection"] - stream["projection"], axis=-1)
    err = np.where(stream["in_view"], err, np.nan)
    fig, ax = plt.subplots(figsize=(10, 3.5))
    for c, name in enumerate(("left", "right")):
        ax.plot(err[:window, c], lw=0.8, label=name)
    ax.axhline(
        IMPULSE_PX, color="k", ls="--", lw=0.8, label=f"impulse > {IMPULSE_PX:g} px"
    )
    ax.set(
        xlabel="state (random exploration, object in view)",
        ylabel="detection error (px, 200x200)",
        yscale="log",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "error_over_time.png", dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    flat = err[np.isfinite(err)]
    ax.hist(flat, bins=np.arange(0, max(flat.max(), IMPULSE_PX) + 2, 2.0))
    ax.axvline(IMPULSE_PX, color="k", ls="--", lw=0.8)
    ax.set(
        xlabel="detection error (px, 200x200)",
        ylabel="camera-states",
        yscale="log",
        title=f"median {np.median(flat):.2f} px, "
        f"impulses {(flat > IMPULSE_PX).mean():.1%}",
    )
    fig.tight_layout()
    fig.savefig(out / "error_histogram.png", dpi=120)
    plt.close(fig)


@dataclasses.dataclass(frozen=True)
class Options:
    """The command line of ``studies/detection_noise.py``."""

    episodes: PositiveInt = 40
    """Episodes of random exploration."""
    steps: PositiveInt = 35
    """N_eps, steps per episode."""
    seed: NonNegativeInt = 0
    """Seed of the env and of the random actions."""
    object_set: str = "train"
    """Object set explored: 'train', 'test', 'all' or a JSON file."""
    out: str = "runs/detection_noise"
    """Folder of the figures, summary.json and stream.npz."""
    cache: str | None = None
    """fixrl cache with the autoencoders (None: $FIXRL_CACHE or ~/.cache/fixrl)."""
    unsquared_norm: bool = False
    """Eq. 5 literally: the error's norm, not its square."""
    bandwidth: PositiveFloat = 1.0
    """Kernel sd, map px."""
    refine_steps: NonNegativeInt = REFINE_STEPS
    """Mean-shift steps after the argmax (0: eq. 6 literally, the cell centre)."""
    refine_bandwidth: PositiveFloat = REFINE_BANDWIDTH
    """Kernel sd of the mean-shift steps, map px."""


def main() -> None:
    a = parse(Options, description=__doc__)
    torch.set_num_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    base = StereoFixationEnv(a.object_set, seed=a.seed, max_steps=a.steps)
    detect = load_detector(
        base.sim.scene_hash(),
        a.cache,
        squared_norm=not a.unsquared_norm,
        bandwidth=a.bandwidth,
        refine_steps=a.refine_steps,
        refine_bandwidth=a.refine_bandwidth,
    )
    env = TransformedEnv(base, Compose(DownsampleGray(), detect))
    # rand_step samples the action spec with torch; seeded after the autoencoders are
    # built (their init draws from torch), so every autoencoder sees the same states
    torch.manual_seed(a.seed)
    stream = explore(env, a.episodes, a.steps)
    names = [o.name for o in base.sim.objects]
    np.savez_compressed(out / "stream.npz", object_names=np.array(names), **stream)
    summary = summarise(stream, names)
    summary["config"] = dataclasses.asdict(a)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot(stream, out)
    print(json.dumps({k: summary[k] for k in ("all", "left", "right", "states")}))
    base.close()


if __name__ == "__main__":
    main()
