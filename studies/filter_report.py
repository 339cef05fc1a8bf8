"""The GP outlier filter on the real detection stream (SII-C3, Fig. 6).

    python studies/filter_report.py [--stream runs/detection_noise/stream.npz]
        [--generate --episodes 60] [--n-gp 1000] [--threshold-px 10] [--trim 0]
        [--out runs/filter_report]

Reads the random-exploration stream of ``studies/detection_noise.py`` (one row per
visited state; ``--generate`` runs that exploration first, which needs the pretrained
autoencoders of ``python -m fixrl.pretrain``), turns consecutive states of an episode
into transitions, feeds them in time order through ``DetectionChange`` +
``GPOutlierFilter`` and scores the removed transitions (after the fit) against the
truth. A state is an *impulse* when, in a camera that sees the object, the detection
is > 20 px from the true projection. Transition t -> t+1 is *corrupted* when s_{t+1} is
an impulse (its reward r_t, eq. 7, is computed from that detection) and *touched* when
s_t or s_{t+1} is (Delta Det is wrong either way). Writes ``report.json``,
``fig6_filter.png`` and ``threshold_sweep.png`` into ``--out``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from fixrl import keys  # noqa: E402
from fixrl.cli import parse  # noqa: E402
from fixrl.experiments.detection_stats import IMPULSE_PX
from fixrl.options import NonNegativeInt, PositiveFloat, PositiveInt  # noqa: E402
from fixrl.transforms.detection_change import (  # noqa: E402
    CAMERA_JOINTS,
    DetectionChange,
)
from fixrl.transforms.gp_filter import GPOutlierFilter  # noqa: E402
from fixrl.transforms.gp_fit import GPLikelihood  # noqa: E402

SWEEP_PX = (5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 30.0)


def generate(path: Path, episodes: int, seed: int) -> None:
    """Run the detection-noise exploration (its script, same format) into ``path``."""
    script = Path(__file__).resolve().parent / "detection_noise.py"
    subprocess.run(
        [
            sys.executable,
            str(script),
            "--episodes",
            str(episodes),
            "--seed",
            str(seed),
            "--out",
            str(path.parent),
        ],
        check=True,
    )


def transitions(s: dict) -> tuple[TensorDict, np.ndarray, np.ndarray]:
    """(transitions t -> t+1 within episodes, index of s_t, index of s_{t+1})."""
    same_episode = s["episode"][1:] == s["episode"][:-1]
    after = np.flatnonzero((s["step"][1:] > 0) & same_episode) + 1
    before = after - 1

    def state(i):
        det = torch.as_tensor(s["detection"][i], dtype=torch.float32)
        return {
            keys.DETECTION_LEFT: det[:, 0],
            keys.DETECTION_RIGHT: det[:, 1],
            keys.JOINTS: torch.as_tensor(s["joints"][i], dtype=torch.float32),
        }

    td = TensorDict({**state(before), "next": state(after)}, batch_size=[len(after)])
    return td, before, after


def with_step_before(td: TensorDict, s: dict, before: np.ndarray, change) -> None:
    """The root keys the two-step test reads: the previous transition's Delta Det
    and ||Delta q|| (0 on an episode's first transition) and the detections and
    joints of t-1 (NaN there), as an env with ``DetectionChange(two_step=True)``
    carries them."""
    has_prev = s["step"][before] > 0
    prev = np.where(has_prev, before - 1, before)
    det = torch.as_tensor(s["detection"][prev], dtype=torch.float32)
    joints = torch.as_tensor(s["joints"][prev], dtype=torch.float32)
    step_before = TensorDict(
        {
            keys.DETECTION_LEFT: det[:, 0],
            keys.DETECTION_RIGHT: det[:, 1],
            keys.JOINTS: joints,
            "next": td.exclude("next").clone(),
        },
        batch_size=td.batch_size,
    )
    one_step = DetectionChange(camera_joints=change.camera_joints)
    nxt = one_step(step_before)["next"]
    first = torch.as_tensor(~has_prev)
    for key in (keys.DETECTION_CHANGE_PX, keys.JOINT_STEP_NORM):
        td[key] = nxt[key].masked_fill(first[:, None], 0.0)
    td[keys.DETECTION_BEFORE] = torch.stack([det[:, 0], det[:, 1]], dim=-2).masked_fill(
        first[:, None, None], float("nan")
    )
    td[keys.JOINTS_BEFORE] = joints.masked_fill(first[:, None], float("nan"))


def scores(removed: np.ndarray, positive: np.ndarray) -> dict:
    hit = int((removed & positive).sum())
    return {
        "positives": int(positive.sum()),
        "removed": int(removed.sum()),
        "true_removed": hit,
        "recall": hit / max(int(positive.sum()), 1),
        "precision": hit / max(int(removed.sum()), 1),
    }


def plot_fig6(out: Path, resid, removed, corrupted, err, threshold, window=600):
    """Fig. 6-like: |Delta Det - f| over time, removed points and impulses marked."""
    n = min(window, len(resid))
    t = np.arange(n)
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    ax.plot(t, resid[:n], lw=0.7, color="C0", label="max_c |ΔDet − f(‖Δq‖)|")
    ax.axhline(threshold, color="k", ls="--", lw=0.8, label=f"th = {threshold:g} px")
    ax.scatter(
        t[removed[:n]],
        resid[:n][removed[:n]],
        s=18,
        color="C3",
        zorder=3,
        label="removed",
    )
    ax.scatter(
        t[corrupted[:n]],
        np.zeros(int(corrupted[:n].sum())),
        marker="x",
        color="k",
        s=20,
        label="s_{t+1} is an impulse",
    )
    ax.set(
        ylabel="px (200×200)",
        yscale="symlog",
        title="Error in object motion estimation after the fit (cf. Fig. 6)",
    )
    ax.legend(fontsize=8, ncol=4)
    bx.plot(t, err[:n], lw=0.7, color="C1")
    bx.axhline(IMPULSE_PX, color="k", ls="--", lw=0.8)
    bx.set(
        xlabel="transition after N_gp",
        ylabel="detection error at t+1 (px)",
        yscale="symlog",
    )
    fig.tight_layout()
    fig.savefig(out / "fig6_filter.png", dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/filter_report.py``."""

    stream: str = "runs/detection_noise/stream.npz"
    """The exploration stream of studies/detection_noise.py."""
    generate: bool = False
    """Run the exploration first if the stream is missing."""
    episodes: PositiveInt = 60
    """Episodes of the exploration (--generate)."""
    seed: NonNegativeInt = 0
    """Seed of the exploration (--generate)."""
    n_gp: PositiveInt = 1000
    """N_gp: transitions before the GP filter is fitted."""
    threshold_px: PositiveFloat = 10.0
    """th: removal threshold in 200x200 pixels."""
    trim: NonNegativeInt = 0
    """trim_iterations (0 = paper)."""
    likelihood: GPLikelihood = "gaussian"
    """GP likelihood (gaussian = paper; student_t = robust fit)."""
    per_camera: bool = False
    """Beyond the paper: f of each camera's own joints (pan, tilt)."""
    two_step: bool = False
    """Beyond the paper: the filter's two-step test (docs/filter.md)."""
    out: str = "runs/filter_report"
    """Folder of report.json and the figures."""


def main() -> None:
    a = parse(Options, description=__doc__)
    stream_path, out = Path(a.stream), Path(a.out)
    if not stream_path.exists():
        if not a.generate:
            sys.exit(
                f"no stream at {stream_path}: run studies/detection_noise.py "
                "or pass --generate"
            )
        generate(stream_path, a.episodes, a.seed)
    out.mkdir(parents=True, exist_ok=True)
    s = dict(np.load(stream_path))
    td, before, after = transitions(s)
    if len(td) <= a.n_gp:
        sys.exit(
            f"the stream has {len(td)} transitions, need more than n_gp={a.n_gp}: "
            "record more episodes (--episodes)"
        )
    filt = GPOutlierFilter(
        n_gp=a.n_gp,
        threshold_px=a.threshold_px,
        trim_iterations=a.trim,
        likelihood=a.likelihood,
        two_step=a.two_step,
    )
    change = DetectionChange(
        camera_joints=CAMERA_JOINTS if a.per_camera else None, two_step=a.two_step
    )
    if a.two_step:
        with_step_before(td, s, before, change)
    filt(change(td))
    post = slice(a.n_gp, None)
    removed = ~td["next", keys.INLIER].squeeze(-1).numpy()[post]
    nxt = td["next"][post]
    resid = filt.residual(nxt[keys.DETECTION_CHANGE_PX], nxt[keys.JOINT_STEP_NORM])
    resid = torch.nan_to_num(resid, nan=1e3).amax(-1).numpy()
    err = np.linalg.norm(s["detection"] - s["projection"], axis=-1)
    impulse = ((err > IMPULSE_PX) & s["in_view"]).any(-1)  # per state
    corrupted = impulse[after][post]
    touched = (impulse[before] | impulse[after])[post]
    both = (impulse[before] & impulse[after])[post]
    sweep = {
        f"{th:g}": {
            "removal_rate": float((resid >= th).mean()),
            "corrupted": scores(resid >= th, corrupted),
            "touched": scores(resid >= th, touched),
        }
        for th in SWEEP_PX
    }
    report = {
        "stream": str(stream_path),
        "transitions": len(td),
        "scored_after_fit": int(len(removed)),
        "n_gp": a.n_gp,
        "threshold_px": a.threshold_px,
        "trim_iterations": a.trim,
        "per_camera_input": a.per_camera,
        "two_step": a.two_step,
        "impulse_state_rate": float(impulse.mean()),
        "removal_rate": float(removed.mean()),
        "corrupted_t1": scores(removed, corrupted),
        "touched_t_or_t1": scores(removed, touched),
        "both_endpoints_impulse": {
            "n": int(both.sum()),
            "removed": int((removed & both).sum()),
        },
        "precision_touched_recall_corrupted": {
            "precision": scores(removed, touched)["precision"],
            "recall": scores(removed, corrupted)["recall"],
        },
        "gp": {
            k: getattr(filt, k).tolist()
            for k in ("lengthscale", "outputscale", "noise", "mean_constant")
        },
        "threshold_sweep": sweep,
        "targets": {"recall": 0.8, "precision": 0.5, "paper_removal_rate": 0.03},
    }
    (out / "report.json").write_text(json.dumps(report, indent=2))
    plot_fig6(out, resid, removed, corrupted, err[after][post].max(-1), a.threshold_px)
    fig, ax = plt.subplots(figsize=(5, 4))
    for name in ("corrupted", "touched"):
        ax.plot(
            [sweep[k][name]["recall"] for k in sweep],
            [sweep[k][name]["precision"] for k in sweep],
            "o-",
            label=name,
        )
    ax.set(
        xlabel="recall", ylabel="precision", title="threshold sweep " + ", ".join(sweep)
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "threshold_sweep.png", dpi=120)
    plt.close(fig)
    print(
        json.dumps(
            {
                k: report[k]
                for k in (
                    "removal_rate",
                    "impulse_state_rate",
                    "corrupted_t1",
                    "touched_t_or_t1",
                )
            }
        )
    )


if __name__ == "__main__":
    main()
