"""The detector in two scenes, object by object: what a change of scene (clutter, a
table, a light) costs its precision near fixation.

    python studies/compare_scenes.py --base docs/results/clutter/clean \
        --other docs/results/clutter/distractors4 --out docs/results/clutter

Reads the ``study.json`` of two runs of ``studies/detection_study.py`` with the same
options but the scene (each with autoencoders pretrained on its own scene), and
writes ``comparison.json`` and ``comparison.md``: per variant and per target object,
the near-fixation median error and impulse rate in each scene and their ratio, and
the worst object's ratio against ``--bound``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from fixrl.cli import parse
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.envs.scene_variation import SCENE_FIELDS, SceneConfig
from fixrl.options import PositiveFloat


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/compare_scenes.py``."""

    base: Path = Path("docs/results/clutter/clean")
    """Folder of the reference scene's study.json."""
    other: Path = Path("docs/results/clutter/distractors4")
    """Folder of the other scene's study.json."""
    out: Path = Path("docs/results/clutter")
    """Folder of comparison.json and comparison.md."""
    bound: PositiveFloat = 1.5
    """The largest acceptable ratio of near-fixation medians, other / base."""


def compare(base: dict, other: dict, bound: float) -> dict:
    """Per variant present in both: each object's near medians and their ratio."""
    out = {}
    for name in sorted(set(base["variants"]) & set(other["variants"])):
        a, b = base["variants"][name]["near"], other["variants"][name]["near"]
        objects = {}
        for obj, s in b["per_object"].items():
            if obj not in a["per_object"]:
                continue
            r = a["per_object"][obj]
            objects[obj] = {
                "median_px": [r["median_px"], s["median_px"]],
                "impulse_rate": [r["impulse_rate"], s["impulse_rate"]],
                "ratio": s["median_px"] / r["median_px"],
            }
        worst = max(objects, key=lambda o: objects[o]["ratio"])
        out[name] = {
            "all": {
                "median_px": [a["all"]["median_px"], b["all"]["median_px"]],
                "impulse_rate": [a["all"]["impulse_rate"], b["all"]["impulse_rate"]],
            },
            "objects": objects,
            "worst": worst,
            "worst_ratio": objects[worst]["ratio"],
            "within_bound": objects[worst]["ratio"] <= bound,
        }
    return out


def _scene(study: dict) -> str:
    """The scene options of a study that differ from the paper's scene."""
    default = dataclasses.asdict(SceneConfig())
    config = study["config"]
    changed = {
        k: config[k] for k in SCENE_FIELDS if config.get(k, default[k]) != default[k]
    }
    if config.get("image_size", FULL_IMAGE_SIZE) != FULL_IMAGE_SIZE:
        changed["image_size"] = config["image_size"]  # rendered at another size
    return ", ".join(f"{k}={v}" for k, v in changed.items()) or "the paper's"


def markdown(result: dict, base: dict, other: dict, bound: float) -> str:
    lines = [
        "# The detector in two scenes, near fixation",
        "",
        f"Reference scene: {_scene(base)}; other: {_scene(other)}. Bound on each "
        f"object's median ratio (other / reference): {bound}.",
    ]
    for name, r in result.items():
        lines += [
            "",
            f"## {name}",
            "",
            f"All objects: median {r['all']['median_px'][0]:.2f} -> "
            f"{r['all']['median_px'][1]:.2f} px, impulses "
            f"{100 * r['all']['impulse_rate'][0]:.1f} -> "
            f"{100 * r['all']['impulse_rate'][1]:.1f} %. Worst object: {r['worst']} "
            f"at {r['worst_ratio']:.2f}x ({'within' if r['within_bound'] else 'above'}"
            f" the bound).",
            "",
            "| object | median (px) | other (px) | ratio | impulses | other |",
            "|---|---|---|---|---|---|",
        ]
        for obj, o in sorted(r["objects"].items(), key=lambda kv: -kv[1]["ratio"]):
            lines.append(
                f"| {obj} | {o['median_px'][0]:.2f} | {o['median_px'][1]:.2f} | "
                f"{o['ratio']:.2f} | {100 * o['impulse_rate'][0]:.1f} % | "
                f"{100 * o['impulse_rate'][1]:.1f} % |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    a = parse(Options, argv, description=__doc__.split("\n\n")[0])
    base = json.loads((a.base / "study.json").read_text())
    other = json.loads((a.other / "study.json").read_text())
    result = compare(base, other, a.bound)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "comparison.json").write_text(json.dumps(result, indent=2) + "\n")
    (a.out / "comparison.md").write_text(markdown(result, base, other, a.bound))
    print(
        json.dumps(
            {n: (r["worst"], round(r["worst_ratio"], 2)) for n, r in result.items()}
        )
    )
    return result


if __name__ == "__main__":
    main()
