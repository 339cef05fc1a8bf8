"""Table II's Markdown: the table beside the paper's values, the budget lines, the
findings with their intervals, the learning-speed table and the per-object table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from fixrl.evaluation.greedy_curve import (
    STAY_BELOW_PX,
)
from fixrl.experiments.table2_stats import (
    CI_LEVEL,
    LABELS,
    PAPER_TABLE_II,
    SHARE_PX,
    STATS,
)


def _per_object_markdown(table: dict, cases: list[str]) -> list[str]:
    lines = [
        "## Per object",
        "",
        "Mean final e_p (px) per object, averaged over seeds "
        "(from each run's `evaluation/per_object.json`).",
        "",
        "![per object](per_object.png)",
        "",
        "| set | object | " + " | ".join(cases) + " |",
        "|---|---|" + "---|" * len(cases),
    ]
    for object_set, objects in table.items():
        for name, by_case in objects.items():
            cells = [f"{by_case[c]:.2f}" if c in by_case else "-" for c in cases]
            lines.append(f"| {object_set} | {name} | " + " | ".join(cells) + " |")
    return lines + [""]


def budget_line(case: str, entry: dict) -> str:
    """'noisy: 2 seeds, 150000 steps, 2000 + 500 episodes per set' from ``budget``."""
    steps = "/".join(map(str, entry["total_steps"]))
    per_set = entry["episodes_per_seed"]
    counts = list(per_set.values())
    if all(c == counts[0] for c in counts):
        episodes = " + ".join(map(str, counts[0])) + " episodes per set"
    else:
        episodes = "; ".join(
            f"{s} " + " + ".join(map(str, n)) + " episodes" for s, n in per_set.items()
        )
    seeds = entry["seeds"]
    return f"{case}: {seeds} seed{'s' * (seeds != 1)}, {steps} steps, {episodes}"


def _label(case: str) -> str:
    return f"{case} ({LABELS[case]})" if case in LABELS else case


def write_table(table: dict, out: Path) -> str:
    """Table II as CSV (one row per set and case), JSON and markdown; returns the md."""
    with open(out / "table_ii.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "set",
                "case",
                *STATS,
                "mean_sd_over_seeds",
                "seeds",
                "episodes",
                *(f"paper_{s}" for s in STATS),
            ]
        )
        for object_set, cases in table.items():
            for case, e in cases.items():
                paper = PAPER_TABLE_II.get(object_set, {}).get(case, ("",) * 3)
                writer.writerow(
                    [
                        object_set,
                        case,
                        *(f"{e[s]:.3f}" for s in STATS),
                        f"{e['mean_sd']:.3f}",
                        e["seeds"],
                        e["episodes"],
                        *paper,
                    ]
                )
    (out / "table_ii.json").write_text(json.dumps(table, indent=2) + "\n")
    cols = [(s, c) for s in table for c in table[s]]
    header = " | ".join(f"{s} {_label(c)}" for s, c in cols)
    lines = [f"| statistic (px) | {header} |", "|---|" + "---|" * len(cols)]
    for stat in STATS:
        cells = []
        for s, c in cols:
            cell = f"{table[s][c][stat]:.2f}"
            if stat == "mean" and table[s][c]["seeds"] > 1:
                cell += f" ± {table[s][c]['mean_sd']:.2f}"
            paper = PAPER_TABLE_II.get(s, {}).get(c)
            cells.append(cell + (f" [{paper[STATS.index(stat)]:.2f}]" if paper else ""))
        lines.append(f"| {stat}(e_p) | " + " | ".join(cells) + " |")
    for px in SHARE_PX:
        shares = [f"{table[s][c]['below_px'][f'{px:g}']:.1%}" for s, c in cols]
        lines.append(f"| share e_p < {px:g} px | " + " | ".join(shares) + " |")
    lines.append(
        "| seeds × episodes | "
        + " | ".join(_seeds_by_episodes(table[s][c]) for s, c in cols)
        + " |"
    )
    markdown = "\n".join(lines) + "\n"
    (out / "table_ii.md").write_text(markdown)
    return markdown


def _seeds_by_episodes(entry: dict) -> str:
    """'3 × 2000', or '2 × (2000, 500)' when the seeds' episode counts differ."""
    per_seed = entry["episodes_per_seed"]
    if len(set(per_seed)) == 1:
        return f"{entry['seeds']} × {per_seed[0]}"
    return f"{entry['seeds']} × ({', '.join(map(str, per_seed))})"


def report_markdown(
    table_md: str,
    speed: dict,
    oracle: dict | None,
    checks: list[dict],
    used: dict,
    included: dict,
    missing: list[str],
    reach_px: float,
    per_object: dict | None = None,
) -> str:
    lines = ["# Reward-noise ablation (SIII-C, SIII-D: Fig. 8, Table II, Fig. 9)", ""]
    lines.append(
        "Budget actually used, per case (the paper: 3 seeds, 150000 steps, 2000 "
        "episodes per set):"
    )
    lines += [""] + [
        f"- {budget_line(case, entry)}" for case, entry in used["cases"].items()
    ]
    lines.append("")
    if used["reduced"]:
        lines.append(
            "**Reduced budget** (fewer seeds, steps or episodes than the paper's, "
            "e.g. a partial sweep): these numbers are not the paper's protocol; "
            "compare trends, not values."
        )
    lines += [
        "",
        "## Table II",
        "",
        "Ours, averaged over seeds (± std of the per-seed means), [the paper's].",
        "",
        table_md,
        "## Findings",
        "",
    ]
    ci = checks and "ci" in checks[0]
    if ci:
        single = [case for case, dirs in included.items() if len(dirs) < 2]
        seeds = max(len(dirs) for dirs in included.values())
        lines += [
            f"Brackets after a ratio: its {CI_LEVEL:.0%} bootstrap interval "
            "(seeds, then episodes within a seed, resampled), and where it lies "
            "against the target. A check is PASS when every interval lies inside "
            "its target, FAIL when one lies outside it, and 'not resolved' when one "
            "straddles a bound, whatever the point estimate. The percentile "
            "bootstrap is used because a ratio of means has no simple exact "
            f"interval; with {seeds} seed{'s' * (seeds != 1)} per case (or fewer) it "
            "is about as "
            "narrow as a normal interval (a t interval over the seeds would be "
            "about twice as wide at 3 seeds), so a verdict here is provisional."
            + (
                f" For the cases with one seed ({', '.join(single)}) it holds the "
                "evaluation's spread only, not the training seeds'."
                if single
                else ""
            ),
            "",
        ]
    for c in checks:
        ours = (
            ", ".join(
                f"{k} = {v:.2f}"
                + (
                    f" [{c['ci'][k][0]:.2f}, {c['ci'][k][1]:.2f}; {c['ci_verdict'][k]}]"
                    if ci
                    else ""
                )
                for k, v in c["ratios"].items()
            )
            or "-"
        )
        ref = ", ".join(f"{k} = {v:.2f}" for k, v in c["paper_ratios"].items())
        lines.append(
            f"- **{c['verdict']}**: {c['check']}: {ours}"
            + (f" (the paper: {ref})" if ref else "")
        )
    lines += [
        "",
        "## Fig. 8: learning curves",
        "",
        "![Fig. 8](fig8_learning_curves.png)",
        "",
        f"Steps to e_p <= {reach_px:g} px: where the exponentially smoothed per-step "
        "e_p under exploration first reaches it. Greedy e_p stays <= "
        f"{STAY_BELOW_PX:g} px: the first step from which every greedy evaluation "
        "during training (fixed episodes) is at or below it; n/a: the run logged "
        "none.",
        "",
        f"| case | steps to e_p <= {reach_px:g} px (mean curve) | per seed "
        f"| greedy e_p stays <= {STAY_BELOW_PX:g} px from, per seed |",
        "|---|---|---|---|",
    ]
    for case, s in speed.items():
        per_seed = ", ".join("never" if v is None else str(v) for v in s["per_seed"])
        mean = "never" if s["mean_curve"] is None else s["mean_curve"]
        greedy = ", ".join(
            {"n/a": "n/a", None: "never"}.get(v, str(v)) for v in s["greedy_per_seed"]
        )
        lines.append(f"| {case} | {mean} | {per_seed} | {greedy} |")
    lines += [
        "",
        "## Fig. 9: CDF of the final error",
        "",
        "![Fig. 9](fig9_cdf.png)",
        "",
    ]
    if per_object:
        lines += _per_object_markdown(per_object, list(included))
    if oracle:
        lines += [
            "## Geometric oracle floor",
            "",
            "e_p at the exact inverse-kinematics fixation "
            "(`fixrl.envs.oracle.oracle_floor`):",
            "",
        ]
        lines += [
            f"- {s} set: mean {o['mean_px']:.2e} px, max {o['max_px']:.2e} px "
            f"over {o['n']} placements"
            for s, o in oracle.items()
        ]
        lines.append("")
    lines += ["## Runs", ""]
    lines += [
        f"- {case}: {', '.join(d.name for d in dirs)}"
        for case, dirs in included.items()
    ]
    if missing:
        lines.append(f"- not finished (left out): {', '.join(missing)}")
    return "\n".join(lines) + "\n"
