"""The report of ``ablation_noise.py``: Fig. 8, Table II, Fig. 9 and the findings.

Reads only what each run folder holds (``config.json``, ``fixation_error.csv``,
``evaluation/errors_{train,test}.csv``), so it does not matter where a run ran.
Statistics follow SIII-D: mean, median and std of the final e_p (eq. 11) over the
evaluation episodes of each policy, then averaged over the seeds ("averaged over three
policies"); the spread of the per-seed means is reported beside them.

Each finding's ratio gets a 95 % percentile-bootstrap interval (beyond the paper): a
replicate resamples the seeds of a case with replacement and, within each seed, its
evaluation episodes with replacement, then takes the seed-averaged mean, so both the
seed-to-seed and the episode-to-episode spread are in it. With one seed per case it
holds the evaluation's spread only, and the report says so.
"""

from __future__ import annotations

import csv
import gzip
import json
import shutil
from pathlib import Path

import numpy as np

from fixrl.training.evaluation import (
    error_cdf,
    exponential_smoothing,
    fixation_stats,
    steps_to_reach,
)
from fixrl.training.greedy_curve import (
    STAY_BELOW_PX,
    read_greedy_curve,
    steps_until_stays_below,
)
from fixrl.training.provenance import markdown_lines, read_provenance
from fixrl.training.run_folder import (
    CONFIG,
    EVALUATION,
    LEARNING_CURVE_PNG,
    PROVENANCE,
    TRAIN_LOG,
    RunFolder,
)

SETS, STATS = ("train", "test"), ("mean", "median", "std")
SHARE_PX = (5.0, 10.0)
"""Table II also gives the share of episodes that end below each of these e_p."""
LABELS = {"noisy": "r_w", "filtered": "r_wf", "supervised": "r_s"}  # Table II columns
PAPER_TABLE_II = {  # px, 200 x 200 frame; mean, median, std of e_p
    "train": {
        "noisy": (14.11, 8.57, 14.66),
        "filtered": (4.95, 4.35, 5.31),
        "supervised": (4.80, 4.28, 3.02),
    },
    "test": {
        "noisy": (17.10, 11.20, 17.77),
        "filtered": (5.92, 4.85, 6.63),
        "supervised": (6.81, 5.39, 8.42),
    },
}
PAPER_BUDGET = {"total_steps": 150_000, "eval_episodes": 2000, "seeds": 3}
NOISY_OVER_FILTERED, FILTERED_VS_SUPERVISED, TEST_VS_TRAIN = 1.5, 0.25, 0.30
MAX_PLOT_POINTS = 2000
BOOTSTRAP_REPLICATES, CI_LEVEL = 2000, 0.95


def curve_file(run_dir: Path) -> Path:
    """The run's per-step e_p file (``RunFolder.curve``)."""
    return RunFolder(run_dir).curve


def finished(run_dir: Path) -> bool:
    """``RunFolder.finished``: trained and evaluated on both sets."""
    return RunFolder(run_dir).finished()


EXPORTED = (CONFIG, PROVENANCE, TRAIN_LOG, LEARNING_CURVE_PNG)
"""Files of a run folder that ``export_run`` copies as they are (beside the gzipped
per-step e_p, the evaluation without its video, and the metric scalars)."""


def export_run(run_dir: Path, dest: Path) -> Path:
    """Copy what the report reads, and the run's logs, into ``dest / run_dir.name``:
    a few MB a run, for ``docs/results/`` (the checkpoint, buffer, wandb files and
    the evaluation video stay behind). Returns the copy's folder."""
    if not finished(run_dir):
        raise ValueError(f"{run_dir} has no finished evaluation: nothing to export")
    out = dest / run_dir.name
    out.mkdir(parents=True, exist_ok=True)
    for name in EXPORTED:
        if (run_dir / name).exists():
            shutil.copy2(run_dir / name, out / name)
    source = curve_file(run_dir)
    if source.suffix == ".gz":
        shutil.copy2(source, out / source.name)
    else:
        # mtime=0: the same run exports byte-identical (no diff on a re-export)
        target = out / f"{source.name}.gz"
        with open(source, "rb") as f, gzip.GzipFile(target, "wb", mtime=0) as g:
            shutil.copyfileobj(f, g)
    shutil.copytree(
        run_dir / EVALUATION,
        out / EVALUATION,
        ignore=shutil.ignore_patterns("*.gif"),
        dirs_exist_ok=True,
    )
    scalars = RunFolder(run_dir).scalars
    if scalars.is_dir():
        shutil.copytree(scalars, RunFolder(out).scalars, dirs_exist_ok=True)
    return out


def load_curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """e_p per training step; a step logged twice (killed, resumed) keeps its last."""
    data = np.loadtxt(curve_file(run_dir), delimiter=",", skiprows=1, ndmin=2)
    steps, first = np.unique(data[::-1, 0], return_index=True)
    return steps.astype(int), data[::-1, 1][first]


def load_errors(run_dir: Path, object_set: str) -> np.ndarray:
    return np.loadtxt(RunFolder(run_dir).errors(object_set), skiprows=1, ndmin=1)


def table_ii(runs: dict[str, list[Path]]) -> dict:
    """{set: {case: mean/median/std averaged over seeds, mean_sd, below_px (the
    share of episodes below each ``SHARE_PX``, averaged over seeds), seeds,
    episodes}}."""
    table = {}
    for object_set in SETS:
        table[object_set] = {}
        for case, dirs in runs.items():
            errors = [load_errors(d, object_set) for d in dirs]
            rows = [fixation_stats(e) for e in errors]
            entry = {s: float(np.mean([r[s] for r in rows])) for s in STATS}
            entry["mean_sd"] = float(np.std([r["mean"] for r in rows]))
            entry["below_px"] = {
                f"{px:g}": float(np.mean([(e < px).mean() for e in errors]))
                for px in SHARE_PX
            }
            entry["seeds"] = len(rows)
            entry["episodes_per_seed"] = [int(r["n"]) for r in rows]
            entry["episodes"] = int(sum(entry["episodes_per_seed"]))
            table[object_set][case] = entry
    return table


def bootstrap_means(
    runs: dict[str, list[Path]], replicates: int = BOOTSTRAP_REPLICATES, seed: int = 0
) -> dict:
    """{set: {case: (replicates,) seed-averaged means}}: seeds, then episodes resampled.

    Replicate r draws k seeds of the case with replacement and, for each draw, a
    bootstrap mean of that seed's episodes; the replicate is their average. The seed
    draw of a replicate is shared by the training and test sets of a case, so a
    test/train ratio keeps each policy paired with itself.
    """
    rng = np.random.default_rng(seed)
    out = {object_set: {} for object_set in SETS}
    rows = np.arange(replicates)[:, None]
    for case, dirs in runs.items():
        pick = rng.integers(len(dirs), size=(replicates, len(dirs)))
        for object_set in SETS:
            per_seed = np.stack(
                [
                    e[rng.integers(e.size, size=(replicates, e.size))].mean(1)
                    for e in (load_errors(d, object_set) for d in dirs)
                ]
            )  # (k, R)
            out[object_set][case] = per_seed[pick, rows].mean(1)
    return out


def learning_curves(runs: dict[str, list[Path]], alpha: float) -> dict:
    """Per case: steps, smoothed e_p per seed (seeds, T) on the common steps."""
    curves = {}
    for case, dirs in runs.items():
        loaded = [load_curve(d) for d in dirs]
        n = min(len(s) for s, _ in loaded)
        raw = np.stack([e[:n] for _, e in loaded])
        smooth = np.stack([exponential_smoothing(r, alpha) for r in raw])
        curves[case] = {"steps": loaded[0][0][:n], "raw": raw, "smooth": smooth}
    return curves


def plot_fig8(curves: dict, reach_px: float, oracle: dict | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for case, c in curves.items():
        every = max(1, len(c["steps"]) // MAX_PLOT_POINTS)
        x, s = c["steps"][::every], c["smooth"][:, ::every]
        (line,) = ax.plot(x, s.mean(0), label=f"{case} (seeds: {len(s)})")
        ax.fill_between(x, s.min(0), s.max(0), color=line.get_color(), alpha=0.2)
    ax.axhline(reach_px, color="gray", ls=":", lw=1, label=f"{reach_px:g} px")
    if oracle:
        floor = np.mean([oracle[s]["mean_px"] for s in SETS])
        ax.axhline(floor, color="k", ls="--", lw=1, label="IK oracle floor")
    ax.set_xlabel("training step")
    ax.set_ylabel("e_p (px), smoothed")
    ax.set_title("Fig. 8: fixation error over training (mean, min-max over seeds)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig9(runs: dict[str, list[Path]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for ax, object_set in zip(axes, SETS, strict=True):
        for case, dirs in runs.items():
            pooled = np.concatenate([load_errors(d, object_set) for d in dirs])
            x, pct = error_cdf(pooled)
            ax.step(np.r_[0.0, x], np.r_[0.0, pct], where="post", label=case)
        ax.set_title(f"{object_set} set")
        ax.set_xlabel("e_p (px)")
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
    _save_panels(
        fig,
        axes,
        "P(e_p^D < e_p) (%)",
        "Fig. 9: CDF of the final fixation error (episodes pooled over seeds)",
        path,
    )


def _save_panels(fig, axes, ylabel: str, title: str, path: Path) -> None:
    """The train/test panel figures' common ending: labels, legend, title, save."""
    import matplotlib.pyplot as plt

    axes[0].set_ylabel(ylabel)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def per_object_table(runs: dict[str, list[Path]]) -> dict:
    """{set: {object: {case: mean e_p over its episodes, averaged over seeds}}}.

    Read from each run's ``evaluation/per_object.json``; a run without it is left out.
    """
    table: dict = {s: {} for s in SETS}
    for case, dirs in runs.items():
        loaded = [
            json.loads(f.read_text())
            for f in (RunFolder(d).per_object for d in dirs)
            if f.exists()
        ]
        for object_set in SETS:
            names = sorted({n for run in loaded for n in run.get(object_set, {})})
            for name in names:
                means = [
                    run[object_set][name]["mean"]
                    for run in loaded
                    if name in run.get(object_set, {})
                ]
                table[object_set].setdefault(name, {})[case] = float(np.mean(means))
    return table


def plot_per_object(table: dict, cases: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    widths = [max(1, len(table[s])) for s in SETS]
    fig, axes = plt.subplots(
        1, 2, figsize=(10, 3.8), sharey=True, gridspec_kw={"width_ratios": widths}
    )
    bar = 0.8 / max(1, len(cases))
    for ax, object_set in zip(axes, SETS, strict=True):
        names = list(table[object_set])
        x = np.arange(len(names))
        for i, case in enumerate(cases):
            ax.bar(
                x + (i - (len(cases) - 1) / 2) * bar,
                [table[object_set][n].get(case, np.nan) for n in names],
                bar,
                label=case,
            )
        ax.set_xticks(x, [n.replace("_", "\n") for n in names], fontsize=7)
        ax.set_title(f"{object_set} set")
        ax.grid(axis="y", alpha=0.3)
    _save_panels(
        fig,
        axes,
        "mean final e_p (px)",
        "Final fixation error per object (averaged over seeds)",
        path,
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
    for object_set in SETS:
        for name, by_case in table[object_set].items():
            cells = [f"{by_case[c]:.2f}" if c in by_case else "-" for c in cases]
            lines.append(f"| {object_set} | {name} | " + " | ".join(cells) + " |")
    return lines + [""]


def _ratios(table: dict, pairs: dict) -> dict:
    """label -> mean e_p of one (set, case) over another's, where both exist.

    Works on Table II (a float per entry) and on bootstrap replicates (an array).
    """
    return {
        label: _mean(table[sa][ca]) / _mean(table[sb][cb])
        for label, ((sa, ca), (sb, cb)) in pairs.items()
        if ca in table[sa] and cb in table[sb]
    }


def _mean(entry):
    return entry["mean"] if isinstance(entry, dict) else entry


def percentile_interval(replicates: np.ndarray) -> list[float]:
    """The ``CI_LEVEL`` percentile interval of bootstrap replicates."""
    tail = 100 * (1 - CI_LEVEL) / 2
    return [float(np.percentile(replicates, q)) for q in (tail, 100 - tail)]


def _ci_verdict(lo: float, hi: float, region: tuple[float, float]) -> str:
    """Where the interval [lo, hi] lies against the pass region [a, b]."""
    a, b = region
    if a <= lo and hi <= b:
        return "inside"
    if hi < a or lo > b:
        return "outside"
    return "straddles"


def findings(table: dict, boot: dict | None = None) -> list[dict]:
    """The issue's checks on Table II's means; ``passed`` None: a case is missing.

    Each check is a pass region of a ratio of means. With ``boot`` (from
    :func:`bootstrap_means`), each ratio also gets its 95 % interval and where that
    interval lies against the region (inside, outside, straddles).
    """
    paper = {
        s: {c: {"mean": v[0]} for c, v in cases.items()}
        for s, cases in PAPER_TABLE_II.items()
    }
    specs = [
        (
            f"noisy mean e_p >= {NOISY_OVER_FILTERED}x filtered, both sets",
            {f"{s}: noisy/filtered": ((s, "noisy"), (s, "filtered")) for s in SETS},
            (NOISY_OVER_FILTERED, np.inf),
        ),
        (
            f"filtered within {FILTERED_VS_SUPERVISED:.0%} of supervised, both sets",
            {
                f"{s}: filtered/supervised": ((s, "filtered"), (s, "supervised"))
                for s in SETS
            },
            (1 - FILTERED_VS_SUPERVISED, 1 + FILTERED_VS_SUPERVISED),
        ),
        (
            f"test set within {TEST_VS_TRAIN:.0%} of the training set, every case",
            {f"{c}: test/train": (("test", c), ("train", c)) for c in table["test"]},
            (1 - TEST_VS_TRAIN, 1 + TEST_VS_TRAIN),
        ),
    ]
    out = []
    for name, pairs, (a, b) in specs:
        ours = _ratios(table, pairs)
        complete = bool(pairs) and len(ours) == len(pairs)
        check = {
            "check": name,
            "ratios": ours,
            "region": [a, b if np.isfinite(b) else None],
            "paper_ratios": _ratios(paper, pairs),
            "passed": (all(a <= r <= b for r in ours.values()) if complete else None),
        }
        if boot is not None:
            ci = {k: percentile_interval(v) for k, v in _ratios(boot, pairs).items()}
            check["ci"] = ci
            check["ci_verdict"] = {
                k: _ci_verdict(lo, hi, (a, b)) for k, (lo, hi) in ci.items()
            }
        check["verdict"] = interval_verdict(check, complete)
        out.append(check)
    return out


def interval_verdict(check: dict, complete: bool) -> str:
    """PASS when every ratio's interval lies inside the target, FAIL when one lies
    outside it, else 'not resolved' (an interval straddles a bound); without
    intervals, the point estimates' verdict, labelled as such."""
    if not complete:
        return "n/a (a case is missing)"
    where = check.get("ci_verdict")
    if where is None:
        return ("PASS" if check["passed"] else "FAIL") + " (point estimates only)"
    if "outside" in where.values():
        return "FAIL"
    return "PASS" if set(where.values()) == {"inside"} else "not resolved"


def greedy_stays_below(run_dir: Path) -> int | str | None:
    """Steps until a run's greedy e_p stays <= ``STAY_BELOW_PX`` ('n/a': no greedy
    curve logged; None: it ends above)."""
    steps, values = read_greedy_curve(run_dir)
    return steps_until_stays_below(steps, values) if steps.size else "n/a"


def budget(runs: dict[str, list[Path]]) -> dict:
    """Per case, the seeds, training steps and evaluation episodes (per set, per seed)
    its runs actually used, read from their folders, against the paper's budget."""
    cases = {}
    for case, dirs in runs.items():
        configs = [RunFolder(d).read_config() for d in dirs]
        cases[case] = {
            "seeds": len(dirs),
            "total_steps": sorted({c["total_steps"] for c in configs}),
            "episodes_per_seed": {
                s: [len(load_errors(d, s)) for d in dirs] for s in SETS
            },
        }
    episodes = [
        n for c in cases.values() for s in SETS for n in c["episodes_per_seed"][s]
    ]
    used = {
        "total_steps": sorted({n for c in cases.values() for n in c["total_steps"]}),
        "eval_episodes": sorted(set(episodes)),
        "seeds": {case: c["seeds"] for case, c in cases.items()},
        "cases": cases,
    }
    reduced = (
        min(used["total_steps"]) < PAPER_BUDGET["total_steps"]
        or min(episodes) < PAPER_BUDGET["eval_episodes"]
        or min(used["seeds"].values()) < PAPER_BUDGET["seeds"]
    )
    return {**used, "paper": PAPER_BUDGET, "reduced": reduced}


def budget_line(case: str, entry: dict) -> str:
    """'noisy: 2 seeds, 150000 steps, 2000 + 500 episodes per set' from ``budget``."""
    steps = "/".join(map(str, entry["total_steps"]))
    per_set = entry["episodes_per_seed"]
    if per_set["train"] == per_set["test"]:
        episodes = " + ".join(map(str, per_set["train"])) + " episodes per set"
    else:
        episodes = "; ".join(
            f"{s} " + " + ".join(map(str, per_set[s])) + " episodes" for s in SETS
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
                paper = PAPER_TABLE_II[object_set].get(case, ("",) * 3)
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
    cols = [(s, c) for s in SETS for c in table[s]]
    header = " | ".join(f"{s} {_label(c)}" for s, c in cols)
    lines = [f"| statistic (px) | {header} |", "|---|" + "---|" * len(cols)]
    for stat in STATS:
        cells = []
        for s, c in cols:
            cell = f"{table[s][c][stat]:.2f}"
            if stat == "mean" and table[s][c]["seeds"] > 1:
                cell += f" ± {table[s][c]['mean_sd']:.2f}"
            paper = PAPER_TABLE_II[s].get(c)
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


def _markdown(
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


def write_report(
    report_dir: Path,
    runs: dict[str, list[Path]],
    *,
    smoothing: float = 0.01,
    reach_px: float = 10.0,
    oracle_placements: int = 2000,
    bootstrap: int = BOOTSTRAP_REPLICATES,
) -> dict:
    """Aggregate the finished runs of each case into ``report_dir``; the summary.

    ``bootstrap``: replicates of each finding's interval (0: no intervals).
    """
    report_dir.mkdir(parents=True, exist_ok=True)
    included = {c: [d for d in dirs if finished(d)] for c, dirs in runs.items()}
    missing = [d.name for dirs in runs.values() for d in dirs if not finished(d)]
    included = {c: dirs for c, dirs in included.items() if dirs}
    if not included:
        (report_dir / "report.md").write_text(
            f"# Reward-noise ablation\n\nNo finished run yet: {', '.join(missing)}\n"
        )
        return {"table": {}, "findings": [], "missing": missing}
    table = table_ii(included)
    table_md = write_table(table, report_dir)
    curves = learning_curves(included, smoothing)
    speed = {
        case: {
            "mean_curve": steps_to_reach(
                c["steps"], c["raw"].mean(0), reach_px, smoothing
            ),
            "per_seed": [
                steps_to_reach(c["steps"], r, reach_px, smoothing) for r in c["raw"]
            ],
            "greedy_per_seed": [greedy_stays_below(d) for d in included[case]],
        }
        for case, c in curves.items()
    }
    oracle = None
    if oracle_placements:
        from fixrl.envs.oracle import oracle_floor

        oracle = {s: oracle_floor(s, oracle_placements, seed=0) for s in SETS}
    plot_fig8(curves, reach_px, oracle, report_dir / "fig8_learning_curves.png")
    plot_fig9(included, report_dir / "fig9_cdf.png")
    per_object = per_object_table(included)
    if not any(per_object.values()):
        per_object = None
    else:
        plot_per_object(per_object, list(included), report_dir / "per_object.png")
    boot = bootstrap_means(included, bootstrap) if bootstrap else None
    checks, used = findings(table, boot), budget(included)
    summary = {
        "table": table,
        "steps_to_reach": speed,
        "reach_px": reach_px,
        "oracle_floor": oracle,
        "findings": checks,
        "budget": used,
        "per_object": per_object,
        "runs": {c: [d.name for d in dirs] for c, dirs in included.items()},
        "provenance": {
            d.name: read_provenance(d) for dirs in included.values() for d in dirs
        },
        "missing": missing,
    }
    (report_dir / "report.json").write_text(json.dumps(summary, indent=2) + "\n")
    (report_dir / "report.md").write_text(
        _markdown(
            table_md,
            speed,
            oracle,
            checks,
            used,
            included,
            missing,
            reach_px,
            per_object,
        )
        + "\n"
        + "\n".join(markdown_lines(included))
    )
    return summary
