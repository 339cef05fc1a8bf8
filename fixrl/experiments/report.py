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

import gzip
import json
import shutil
from pathlib import Path

from fixrl.experiments.table2_figures import plot_fig8, plot_fig9, plot_per_object
from fixrl.experiments.table2_markdown import budget_line, report_markdown, write_table
from fixrl.experiments.table2_stats import (
    BOOTSTRAP_REPLICATES,
    CI_LEVEL,
    SETS,
    _ci_verdict,
    bootstrap_means,
    budget,
    findings,
    greedy_stays_below,
    interval_verdict,
    learning_curves,
    load_curve,
    load_errors,
    per_object_table,
    percentile_interval,
    sets_of,
    table_ii,
)
from fixrl.training.learning_curve import steps_to_reach
from fixrl.training.provenance import markdown_lines, read_provenance
from fixrl.training.run_folder import (
    CONFIG,
    EVALUATION,
    LEARNING_CURVE_PNG,
    PROVENANCE,
    TRAIN_LOG,
    RunFolder,
)


def curve_file(run_dir: Path) -> Path:
    """The run's per-step e_p file (``RunFolder.curve``)."""
    return RunFolder(run_dir).curve


def finished(run_dir: Path) -> bool:
    """``RunFolder.finished``: trained and evaluated on both sets."""
    return RunFolder(run_dir).finished()


__all__ = [  # the report's parts, as earlier releases exposed them here
    "CI_LEVEL",
    "SETS",
    "_ci_verdict",
    "bootstrap_means",
    "budget",
    "budget_line",
    "export_run",
    "findings",
    "finished",
    "interval_verdict",
    "load_curve",
    "load_errors",
    "percentile_interval",
    "table_ii",
    "write_report",
    "write_table",
]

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
    if out.exists() and out.resolve() == run_dir.resolve():
        return out  # already there: the sweep reads the copy itself, or a link to it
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
    sets = sets_of(included)  # train, test and, where every run has it, eval
    table = table_ii(included, sets)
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
    plot_fig9(included, report_dir / "fig9_cdf.png", sets)
    per_object = per_object_table(included, sets)
    if not any(per_object.values()):
        per_object = None
    else:
        plot_per_object(per_object, list(included), report_dir / "per_object.png")
    boot = bootstrap_means(included, bootstrap, sets=sets) if bootstrap else None
    checks, used = findings(table, boot), budget(included, sets)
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
        report_markdown(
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
