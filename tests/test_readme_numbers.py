"""Every figure of the README is its committed artifact's, as written there."""

import json
import re
from pathlib import Path

import pytest

from fixrl.experiments.table2_stats import greedy_stays_below

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
README = (ROOT / "README.md").read_text()
SETS = ("train", "test", "eval")
LEVER = "lever_denoising_silhouette"  # the default's runs, linked as filtered_s<k>


def _json(path: str) -> dict:
    return json.loads((RESULTS / path).read_text())


def _interval(ratio: float, ci) -> str:
    """A ratio with its 95 % interval as the README writes it: "r [lo, hi]"."""
    return "{:.2f} [{:.2f}, {:.2f}]".format(ratio, *ci)


def _intervals(group: dict) -> str:
    """A report group's train and test ratios with their intervals, "a / b"."""
    return " / ".join(
        _interval(group["ratio"][s], group["ratio_ci95"][s]) for s in ("train", "test")
    )


def _claims() -> list[tuple[str, str]]:
    """(README text, where it comes from) for every figure the README quotes."""
    out = []
    default = _json("table2_denoising/report/report.json")["table"]
    out.append(
        (
            "{:.2f} ± {:.2f} px on the training objects and {:.2f} ± {:.2f} px on the "
            "test objects [the paper: 4.95 / 5.92], {:.2f} ± {:.2f} px on the "
            "evaluation-only set (3 seeds".format(
                *(
                    default[s]["lever_denoising_silhouette"][k]
                    for s in ("train", "test", "eval")
                    for k in ("mean", "mean_sd")
                )
            ),
            "the default learner of 0.3.0: table2_denoising report",
        )
    )
    first = _json("table2_anomaly/report/report.json")["table"]
    ratio = _json("table2_denoising/vs_default/report.json")["groups"]
    ratio = ratio["denoising_silhouette"]
    out.append(
        (
            "ends at {:.2f} / {:.2f} / {:.2f} px: the new detector gives ".format(
                *(first[s]["lever_anomaly_input"]["mean"] for s in SETS)
            )
            + " / ".join(
                _interval(ratio["ratio"][s], ratio["ratio_ci95"][s]) for s in SETS
            )
            + " of its error",
            "0.3.0's first colour detector, and the new one over it, three seeds each",
        )
    )
    cylinder = [
        _json(f"table2_denoising/{LEVER}_s{k}/evaluation/per_object.json")["eval"][
            "grey_large_cylinder"
        ]["mean"]
        for k in (0, 1, 2)
    ]
    outline = _json("detection/mask_centroid/mask_centroid.json")["sets"]["eval"]
    out.append(
        (
            "large cylinder ends at {:.2f}–{:.2f} px, where even a perfect silhouette "
            "is {:.2f} px off".format(
                min(cylinder),
                max(cylinder),
                outline["grey_large_cylinder"]["median_px"],
            ),
            "the default's three seeds per object, mask_centroid.json",
        )
    )
    supervised = [
        _json(f"table2_maps/supervised_s{k}/evaluation/table.json") for k in (0, 1)
    ]
    out.append(
        (
            "seeds 0 and 1: {:.2f} / {:.2f} and {:.2f} / {:.2f} px".format(
                *(run[s]["mean"] for run in supervised for s in ("train", "test"))
            ),
            "supervised on 0.3.0's first colour detector",
        )
    )
    report = _json("table2/report/report.json")
    table = report["table"]
    for case in ("noisy", "filtered", "supervised"):
        train, test = table["train"][case], table["test"][case]
        out.append(
            (
                f"{train['mean']:.2f} ± {train['mean_sd']:.2f} [",
                f"table2 report: train {case}",
            )
        )
        out.append(
            (
                f"{test['mean']:.2f} ± {test['mean_sd']:.2f} [",
                f"table2 report: test {case}",
            )
        )
    paper = (table["train"]["paper"]["mean"], table["test"]["paper"]["mean"])
    out.append((f"| {paper[0]:.2f} | {paper[1]:.2f} |", "table2 report: paper row"))
    for check in report["findings"]:
        for label, ratio in check["ratios"].items():
            lo, hi = check["ci"][label]
            if label.startswith(("train: f", "test: f", "train: n", "test: n")):
                out.append(
                    (f"{ratio:.2f} [{lo:.2f}, {hi:.2f}]", f"table2 finding {label}")
                )
    out.append(
        (
            "supervised's interval, [{:.2f}, {:.2f}]".format(
                *report["findings"][2]["ci"]["supervised: test/train"]
            ),
            "table2 finding supervised: test/train",
        )
    )
    train = _json("bench_train.json")
    out.append(
        (
            f"{train['recipe_async_iter_per_s']:.1f} (sync "
            f"{train['recipe_sync_iter_per_s']:.1f})",
            "bench_train.json",
        )
    )
    greedy = _json("bench_greedy_eval.json")
    out.append((f"+{100 * greedy['cost']:.1f} % training time", "bench_greedy_eval"))
    out.append((f"{greedy['greedy_s_per_eval']:.1f} s each", "bench_greedy_eval"))
    overlap = _json("bench_adaptive_overlap.json")
    out.append(
        (
            f"(`--adapt-overlap`) {100 * overlap['adaptive_cost']:.0f} % of the sync "
            f"loop's time, in line (the default) "
            f"{100 * overlap['adaptive_cost_baseline']:.0f} %",
            "bench_adaptive_overlap.json",
        )
    )
    share = overlap["adaptation_share"]["recipe_sync_adaptive_baseline"]
    added = share / (1 - share)  # the loop's time inside the calls, as a cost
    out.append((f"({100 * added:.0f} % from its time inside the calls)", "share"))
    evaluation = _json("bench_eval.json")["median_seconds"]
    out.append(
        (
            f"{evaluation['parallel']:.1f} s vs {evaluation['serial']:.1f} s",
            "bench_eval.json",
        )
    )
    gray = _json("detection/study.json")["variants"]["gray-kde"]["near"]["all"]
    denoising = {
        group: _json(f"detection/denoising/{group}/study.json")["variants"]
        for group in ("all", "eval")
    }
    ours = denoising["all"]["rgb-silhouette-floor-occluders0.5"]["near"]["all"]
    impulses = "no impulses" if ours["impulse_rate"] == 0 else "impulses"
    out.append(
        (
            f"median error {ours['median_px']:.2f} px and {impulses}, against "
            f"{gray['median_px']:.2f} px and {100 * gray['impulse_rate']:.1f} %",
            "the default detector's and the paper's, detection studies",
        )
    )
    box = [
        denoising["eval"][v]["near"]["per_object"]["violet_large_box"]
        for v in ("rgb-blob-floor-occluders0.5", "rgb-blob-floor")
    ]
    out.append(
        (
            f"found at {box[0]['median_px']:.2f} px instead of lost in "
            f"{100 * box[1]['impulse_rate']:.1f} % of its views",
            "denoising",
        )
    )
    cone = _json("detection/mask_centroid/mask_centroid.json")["sets"]["test"]
    out.append(
        (
            f"cone's outline is {cone['blue_cone']['median_px']:.2f} px off its centre",
            "mask_centroid.json",
        )
    )
    clutter = _json("clutter/denoising_silhouette/comparison.json")[
        "rgb-silhouette-floor-occluders0.5"
    ]
    worst = clutter["objects"][clutter["worst"]]
    out.append(
        (
            "median goes from {:.2f} to {:.2f} px".format(*clutter["all"]["median_px"]),
            "clutter comparison, today's detector",
        )
    )
    out.append(
        (
            "from {:.2f} to {:.2f} px ({:.2f}×".format(
                *worst["median_px"], clutter["worst_ratio"]
            ),
            "clutter comparison, today's detector",
        )
    )
    table = _json("table2_combined/report/table_ii.json")
    combined = {s: table[s]["lever_combined"] for s in ("train", "test")}
    vs = _json("table2_combined/vs_default/report.json")["groups"]["lever_combined"]
    stays = {
        greedy_stays_below(RESULTS / "table2_combined" / f"lever_combined_s{k}")
        for k in (0, 1, 2)
    }
    assert len(stays) == 1  # the README says "from 15,000 steps" for every seed
    out.append(
        (
            f"{combined['train']['mean']:.2f} / {combined['test']['mean']:.2f} px, "
            f"{_intervals(vs)} of the default's",
            "table2_combined seeds 0-2",
        )
    )
    out.append(
        (f"greedy at or below 5 px from {stays.pop():,} steps", "table2_combined")
    )
    vs = _json("bench_train_default_vs_020.json")["speedup_async"]
    out.append(
        (f"today's default trains at {vs:.2f}× its", "bench_train --baseline-root")
    )
    render = _json("bench_train_render100.json")
    out.append(
        (
            "async {:.1f} it/s: {:.2f}× the default ({:.1f}) and {:.2f}× the checkout "
            "({:.1f}; the default {:.2f}× it in this run)".format(
                render["case_async_iter_per_s"],
                render["case_speed_async"],
                render["recipe_async_iter_per_s"],
                render["case_speedup_async"],
                render["baseline_async_iter_per_s"],
                render["speedup_async"],
            ),
            "bench_train --case lever_render100",
        )
    )
    vs020 = _json("bench_train_default_vs_020.json")
    out.append(
        (
            "async {:.2f}× ({:.1f} against {:.1f} it/s), sync {:.2f}×: the batch of 32 "
            "doubles an update ({:.1f} against {:.1f} ms)".format(
                vs020["speedup_async"],
                vs020["recipe_async_iter_per_s"],
                vs020["baseline_async_iter_per_s"],
                vs020["speedup_sync"],
                vs020["update_ms"]["recipe_async"],
                vs020["update_ms"]["baseline_async"],
            ),
            "bench_train --baseline-root 8e14e6b, the measured table",
        )
    )
    maps = _json("sb3/fixrl_10k_denoising/report.json")["cases"]["default"]
    out.append(
        (
            "the default ends at {:.2f} / {:.2f} px over three seeds, ".format(
                maps["train"]["mean"], maps["test"]["mean"]
            )
            + " / ".join(
                _interval(maps[s]["ratio_to_reference"], maps[s]["ratio_ci"])
                for s in ("train", "test")
            )
            + " of SAC's error",
            "SB3 side by side, the 0.3.0 default at three seeds",
        )
    )
    clutter = _json("clutter/learner_denoising/report.json")
    finals = [clutter["arms"][f"clutter_s{k}"]["final"] for k in (0, 1)]
    group = clutter["groups"]["clutter"]
    out.append(
        (
            "Today's default learns on that table to "
            + " and ".join(
                "{:.2f} / {:.2f}".format(f["train"]["mean"], f["test"]["mean"])
                for f in finals
            )
            + f" px (two seeds, two layouts), {_intervals(group)} times",
            "the cluttered table at today's default, seeds 0 and 1",
        )
    )
    full = _json("changing_scene/light_full/report.json")["arms"]
    adaptive, frozen = full["adaptive"], full["frozen"]
    ratio = adaptive["ratio_to_reference"]
    out += [
        (
            "the adaptive run ends at {:.2f} / {:.2f} px, {:.2f}× / {:.2f}×".format(
                adaptive["final"]["train"]["mean"],
                adaptive["final"]["test"]["mean"],
                ratio["train"],
                ratio["test"],
            ),
            "light change at the full budget: adaptive",
        ),
        (
            "the frozen one at {:.2f} / {:.2f} px".format(
                frozen["final"]["train"]["mean"], frozen["final"]["test"]["mean"]
            ),
            "light change at the full budget: frozen",
        ),
    ]
    return out


@pytest.mark.parametrize(("text", "source"), _claims())
def test_the_readme_quotes_the_artifact(text, source):
    assert text in " ".join(README.split()), f"{source}: {text!r} not in README.md"


def test_the_impulse_study_figures_are_the_reports():
    """The README's impulse-study ratios, with their intervals, are in its report."""
    study = " ".join(
        (RESULTS / "impulse_study/report/impulse_study.md").read_text().split()
    )
    section = README[README.index("A controlled study") :].split("\n\n")[0]
    quoted = re.findall(r"\d+\.\d\d \[\d+\.\d\d, \d+\.\d\d\]", section)
    assert quoted and all(q in study for q in quoted), quoted
