"""Table II's statistics from run folders: per-case means over seeds, bootstrap
intervals over seeds then episodes, the findings and their verdicts, the budget used.

Pure functions of run folders (``RunFolder``); ``fixrl.experiments.report``
assembles them with the figures and the Markdown into the sweep's report.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fixrl.evaluation.episodes import fixation_stats
from fixrl.evaluation.greedy_curve import (
    read_greedy_curve,
    steps_until_stays_below,
)
from fixrl.training.learning_curve import exponential_smoothing
from fixrl.training.run_folder import RunFolder

SETS, STATS = ("train", "test"), ("mean", "median", "std")
"""The paper's two object sets, which every run is evaluated on."""
EXTRA_SETS = ("eval",)
"""Sets beyond the paper's, reported where every run was evaluated on them: the
evaluation-only objects (``assets/objects/eval.json``)."""
EVAL_VS_TEST = 1.3
"""Target: the evaluation set's mean e_p at most this times the test set's."""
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
BOOTSTRAP_REPLICATES, CI_LEVEL = 2000, 0.95


def load_curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """e_p per training step; a step logged twice (killed, resumed) keeps its last."""
    data = np.loadtxt(RunFolder(run_dir).curve, delimiter=",", skiprows=1, ndmin=2)
    steps, first = np.unique(data[::-1, 0], return_index=True)
    return steps.astype(int), data[::-1, 1][first]


def load_errors(run_dir: Path, object_set: str) -> np.ndarray:
    return np.loadtxt(RunFolder(run_dir).errors(object_set), skiprows=1, ndmin=1)


def sets_of(runs: dict[str, list[Path]]) -> tuple[str, ...]:
    """The object sets to report: ``SETS``, then each of ``EXTRA_SETS`` that every
    run was evaluated on."""
    dirs = [d for ds in runs.values() for d in ds]
    extra = tuple(
        s
        for s in EXTRA_SETS
        if dirs and all(RunFolder(d).errors(s).exists() for d in dirs)
    )
    return SETS + extra


def table_ii(runs: dict[str, list[Path]], sets: tuple[str, ...] = SETS) -> dict:
    """{set: {case: mean/median/std averaged over seeds, mean_sd, below_px (the
    share of episodes below each ``SHARE_PX``, averaged over seeds), seeds,
    episodes}}, for each of ``sets``."""
    table = {}
    for object_set in sets:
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
    runs: dict[str, list],
    replicates: int = BOOTSTRAP_REPLICATES,
    seed: int = 0,
    sets: tuple[str, ...] = SETS,
    errors: Callable[[object, str], np.ndarray] = load_errors,
) -> dict:
    """{set: {case: (replicates,) seed-averaged means}}: seeds, then episodes resampled.

    Replicate r draws k seeds of the case with replacement and, for each draw, a
    bootstrap mean of that seed's episodes; the replicate is their average. The seed
    draw of a replicate is shared by all the sets of a case, so a test/train ratio
    keeps each policy paired with itself. ``errors(run, set)`` gives a run's final
    e_p per episode (default: a run folder's evaluation CSV).
    """
    rng = np.random.default_rng(seed)
    out = {object_set: {} for object_set in sets}
    rows = np.arange(replicates)[:, None]
    for case, dirs in runs.items():
        pick = rng.integers(len(dirs), size=(replicates, len(dirs)))
        for object_set in sets:
            per_seed = np.stack(
                [
                    e[rng.integers(e.size, size=(replicates, e.size))].mean(1)
                    for e in (errors(d, object_set) for d in dirs)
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


def per_object_table(runs: dict[str, list[Path]], sets: tuple[str, ...] = SETS) -> dict:
    """{set: {object: {case: mean e_p over its episodes, averaged over seeds}}}.

    Read from each run's ``evaluation/per_object.json``; a run without it is left out.
    """
    table: dict = {s: {} for s in sets}
    for case, dirs in runs.items():
        loaded = [
            json.loads(f.read_text())
            for f in (RunFolder(d).per_object for d in dirs)
            if f.exists()
        ]
        for object_set in sets:
            names = sorted({n for run in loaded for n in run.get(object_set, {})})
            for name in names:
                means = [
                    run[object_set][name]["mean"]
                    for run in loaded
                    if name in run.get(object_set, {})
                ]
                table[object_set].setdefault(name, {})[case] = float(np.mean(means))
    return table


def _ratios(table: dict, pairs: dict) -> dict:
    """label -> mean e_p of one (set, case) over another's, where both exist.

    Works on Table II (a float per entry) and on bootstrap replicates (an array).
    """
    return {
        label: _mean(table[sa][ca]) / _mean(table[sb][cb])
        for label, ((sa, ca), (sb, cb)) in pairs.items()
        if ca in table.get(sa, {}) and cb in table.get(sb, {})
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
    """The paper's claims as checks on Table II's means (``passed`` None: a case
    is missing).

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
    if "eval" in table:  # beyond the paper: objects no run trains on
        specs.append(
            (
                f"evaluation set at most {EVAL_VS_TEST:g}x the test set, every case",
                {f"{c}: eval/test": (("eval", c), ("test", c)) for c in table["eval"]},
                (0.0, EVAL_VS_TEST),
            )
        )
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


def budget(runs: dict[str, list[Path]], sets: tuple[str, ...] = SETS) -> dict:
    """Per case, the seeds, training steps and evaluation episodes (per set, per seed)
    its runs actually used, read from their folders, against the paper's budget."""
    cases = {}
    for case, dirs in runs.items():
        configs = [RunFolder(d).read_config() for d in dirs]
        cases[case] = {
            "seeds": len(dirs),
            "total_steps": sorted({c["total_steps"] for c in configs}),
            "episodes_per_seed": {
                s: [len(load_errors(d, s)) for d in dirs] for s in sets
            },
        }
    episodes = [
        n for c in cases.values() for s in sets for n in c["episodes_per_seed"][s]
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
