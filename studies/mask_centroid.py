"""Where an object's silhouette puts its centre: the offset between the centroid of
the pixels the object covers and the exact projection of its centre of gravity, per
object, with the head fixating it exactly.

    python studies/mask_centroid.py --out docs/results/detection/mask_centroid

A label-free detector sees what the object changes in the image, not where its
centre of gravity projects: a tall object seen from above shows its top face, and a
shaded side may not differ from the table. So even a perfect silhouette detector
(here the true mask, from two renders, with the object and with it parked off the
table; ``studies/object_footprint.py``) has this offset, and a policy driven to
centre it ends at about its norm from the exact fixation (e_p, eq. 11, for the mean
over the two cameras). The detector's own error near fixation
(``studies/detection_study.py``) is bounded below by it only where its centre
follows the silhouette (``--detector-center silhouette``).

Each placement is rendered at the oracle's joints (``Simulator.oracle_joints``) in the
full 200 x 200 frame; a pixel is covered where the summed RGB difference exceeds
``--threshold`` (0-255 values). Writes ``mask_centroid.json``: per set and object the
median offset norm (e_p units), its 90th percentile, the median (du, dv) of the
left camera, and the placements used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from tqdm import tqdm

from fixrl.cli import parse
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.envs.stereo_fixation import StereoFixationEnv
from fixrl.options import NON_EMPTY, PositiveInt


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/mask_centroid.py``."""

    sets: Annotated[tuple[str, ...], NON_EMPTY] = ("train", "test", "eval")
    """Object sets to measure."""
    placements: PositiveInt = 60
    """Placements per set (each object's share at random, as in training)."""
    threshold: PositiveInt = 10
    """Covered: the summed RGB difference exceeds this (0-255 scale)."""
    seed: int = 0
    detection: tuple[Path, ...] = (
        Path("docs/results/detection/denoising/all/study.json"),
        Path("docs/results/detection/denoising/eval/study.json"),
    )
    """Detection studies (``studies/detection_study.py``) whose near-fixation medians
    the table sets beside the offsets ((): none)."""
    variant: str = "rgb-silhouette-floor-occluders0.5"
    """The detection studies' variant to read."""
    policy: tuple[Path, ...] = (
        Path(
            "docs/results/table2_denoising/lever_denoising_silhouette_s0/"
            "evaluation/per_object.json"
        ),
    )
    """Runs' ``evaluation/per_object.json`` whose mean e_p per object the table sets
    beside them, averaged over the runs ((): none)."""
    out: Path = Path("docs/results/detection/mask_centroid")
    """Folder of mask_centroid.json, table.md and mask_centroid.png."""
    measured: Path | None = None
    """A ``mask_centroid.json`` whose offsets to tabulate again beside
    ``--detection`` and ``--policy``, instead of rendering (None: render)."""


COLUMNS = ("mask_px", "detector_px", "policy_px")
"""A row's figures, in the table's order: the true mask's offset, the detector's
near-fixation median, the policies' mean e_p."""


def mask_offsets(env: StereoFixationEnv, threshold: int) -> np.ndarray | None:
    """Per camera, the covered pixels' centroid minus the exact projection of the
    object's centre, (2, 2) in the 200 x 200 frame, at the current joints (None when
    a camera sees no covered pixel). The objects are parked afterwards."""
    sim = env.sim
    uv_left, uv_right, _ = sim.projections_px()
    scale = FULL_IMAGE_SIZE / sim.config.image_size  # the render's px -> 200 x 200
    with_object = np.stack(sim.render()).astype(np.int32)
    sim.park_objects()
    empty = np.stack(sim.render()).astype(np.int32)
    covered = np.abs(with_object - empty).sum(-1) > threshold  # (2, H, W)
    offsets = []
    for mask, uv in zip(covered, (uv_left, uv_right), strict=True):
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            return None
        # pixel (row, col) has its centre at (col + 0.5, row + 0.5) in (u, v)
        centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5]) * scale
        offsets.append(centroid - uv)
    return np.array(offsets)


def measure(opts: Options) -> dict:
    """Per set and object: the offsets' summary at exact fixation."""
    out = {}
    for name in opts.sets:
        env = StereoFixationEnv(name, seed=opts.seed)
        rows: dict[str, list[tuple[np.ndarray, float]]] = {}
        for i in tqdm(range(opts.placements), desc=name, leave=False):
            env.set_seed(opts.seed + i, static_seed=True)
            env.reset()
            env.set_joints(env.sim.oracle_joints())
            obj = env.sim.objects[env.sim.object_index].name
            offsets = mask_offsets(env, opts.threshold)
            if offsets is not None:
                rows.setdefault(obj, []).append(offsets)
        env.close()
        out[name] = {}
        for obj in sorted(rows):
            offs = np.array(rows[obj])  # (n, 2 cameras, 2)
            e_p = np.linalg.norm(offs, axis=-1).mean(-1)  # eq. 11 of the offsets
            out[name][obj] = {
                "median_px": round(float(np.median(e_p)), 3),
                "p90_px": round(float(np.percentile(e_p, 90)), 3),
                "median_du_dv_left": [
                    round(float(v), 3) for v in np.median(offs[:, 0], axis=0)
                ],
                "placements": int(len(offs)),
            }
    return out


def beside(opts: Options, sets: dict) -> list[dict]:
    """One row per object: the mask's offset, the detector's near-fixation median
    (``--detection``) and the policies' mean e_p (``--policy``; None where absent)."""
    detected: dict[str, float] = {}
    for path in opts.detection:
        study = json.loads(path.read_text())
        near = study["variants"][opts.variant]["near"]["per_object"]
        detected |= {obj: row["median_px"] for obj, row in near.items()}
    policies = [json.loads(path.read_text()) for path in opts.policy]
    rows = []
    for name, objects in sets.items():
        for obj, row in objects.items():
            e_p = [
                run[name][obj]["mean"] for run in policies if obj in run.get(name, {})
            ]
            rows.append(
                {
                    "set": name,
                    "object": obj,
                    "mask_px": row["median_px"],
                    "detector_px": detected.get(obj),
                    "policy_px": float(np.mean(e_p)) if e_p else None,
                }
            )
    return rows


def set_means(rows: list[dict]) -> dict:
    """Per set, the mean over its objects of each column (each object at an equal
    share, as the evaluation draws them; None where an object lacks the column), and
    each set's means over the test set's. With the mask column this bounds what a
    silhouette-centring policy can reach on a set, and with the detector's what a
    policy centring its own detection exactly would end at."""
    out: dict[str, dict] = {}
    for name in dict.fromkeys(r["set"] for r in rows):
        objects = [r for r in rows if r["set"] == name]
        out[name] = {
            key: (
                None
                if any(r[key] is None for r in objects)
                else round(float(np.mean([r[key] for r in objects])), 3)
            )
            for key in COLUMNS
        }
    reference = out.get("test")
    for name, means in out.items():
        if reference is None or name == "test":
            continue
        means["over_test"] = {
            key: (
                None
                if means[key] is None or not reference[key]
                else round(means[key] / reference[key], 3)
            )
            for key in COLUMNS
        }
    return out


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def write_table(rows: list[dict], means: dict, path: Path) -> None:
    lines = [
        "| set | object | mask centroid - projection (px, median) "
        "| detector near fixation (px, median) | policy e_p (px, mean) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [r[key] for key in COLUMNS]
        lines.append(
            f"| {r['set']} | {r['object']} | " + " | ".join(map(_cell, cells)) + " |"
        )
    for name, m in means.items():
        cells = " | ".join(_cell(m[key]) for key in COLUMNS)
        lines.append(f"| {name} | **mean over objects** | {cells} |")
        if "over_test" in m:
            ratios = " | ".join(
                "-" if m["over_test"][k] is None else f"{m['over_test'][k]:.2f}x"
                for k in COLUMNS
            )
            lines.append(f"| {name} | **over the test set's** | {ratios} |")
    path.write_text("\n".join(lines) + "\n")


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(rows))
    series = (
        ("mask_px", "true mask's centroid (a perfect silhouette)"),
        ("detector_px", "detector near fixation"),
        ("policy_px", "policy's final e_p"),
    )
    fig, ax = plt.subplots(figsize=(max(8, 0.5 * len(rows)), 4))
    for k, (key, label) in enumerate(series):
        values = [np.nan if r[key] is None else r[key] for r in rows]
        ax.bar(x + (k - 1) * 0.27, values, 0.27, label=label)
    ax.set_xticks(x, [f"{r['object']} ({r['set']})" for r in rows], rotation=70)
    ax.set_ylabel("px (200 x 200 frame)")
    ax.set_title("Offset of the object's silhouette from its centre's projection")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    opts = parse(Options, argv, description=__doc__.split("\n\n")[0])
    result = {"options": {k: str(v) for k, v in vars(opts).items()}}
    if opts.measured is None:
        result["sets"] = measure(opts)
    else:
        if not opts.measured.is_file():
            raise SystemExit(
                f"--measured {opts.measured}: no such file; give a mask_centroid.json "
                "written by this study, or leave --measured out to render"
            )
        measured = json.loads(opts.measured.read_text())
        result["options"] |= {
            k: measured["options"][k]
            for k in ("sets", "placements", "threshold", "seed")
        }
        result["sets"] = measured["sets"]
    rows = beside(opts, result["sets"])
    result["set_means"] = set_means(rows)
    opts.out.mkdir(parents=True, exist_ok=True)
    (opts.out / "mask_centroid.json").write_text(json.dumps(result, indent=2) + "\n")
    write_table(rows, result["set_means"], opts.out / "table.md")
    plot(rows, opts.out / "mask_centroid.png")
    for name, objects in result["sets"].items():
        for obj, row in objects.items():
            du, dv = row["median_du_dv_left"]
            print(
                f"{name:6s} {obj:22s} median {row['median_px']:5.2f} px  "
                f"p90 {row['p90_px']:5.2f}  left (du, dv) ({du:+.2f}, {dv:+.2f})  "
                f"n={row['placements']}"
            )
    return result


if __name__ == "__main__":
    main()
