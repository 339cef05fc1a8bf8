"""fixrl's learners beside SB3's on the same seeded placements: seeds pooled per case.

    python studies/sb3_side_by_side_report.py \
        --side docs/results/sb3/fixrl_10k/side_by_side.json \
               docs/results/sb3/fixrl_10k_levers/side_by_side.json \
        --sac docs/results/sb3/sac_supervised.json \
        --runs docs/results/sb3/fixrl_10k/runs docs/results/sb3/fixrl_10k_levers/runs \
        --out docs/results/sb3/fixrl_10k_levers

Each ``--side`` file is an ``examples/sb3_supervised.py --fixrl ...`` report; its
policies named ``NAME`` and ``NAME_s<k>`` form the case NAME (``s<k>`` alone: the
case ``default``). Per case and object set: each seed's mean final e_p (eq. 11), their
mean, and for reports that hold each episode's error (``errors_px``) a 95 % interval
from a bootstrap over seeds, then episodes
(``fixrl.experiments.table2_stats.bootstrap_means``); its ratio to SB3's mean (a fixed
reference: its report holds one seed's summary). With ``--runs``, each seed's greedy
e_p at ``--greedy-step`` from its exported run folder (``<runs>/<policy name>``).
Writes ``report.json`` and ``report.md``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from fixrl.cli import parse, usage_error
from fixrl.evaluation.greedy_curve import read_greedy_curve
from fixrl.experiments.table2_stats import bootstrap_means, percentile_interval
from fixrl.options import NON_EMPTY, PositiveInt

SETS = ("train", "test")
SEED = re.compile(r"^(?:(?P<case>.+)_)?s(?P<seed>\d+)$")


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/sb3_side_by_side_report.py``."""

    side: Annotated[tuple[str, ...], NON_EMPTY]
    """``examples/sb3_supervised.py --fixrl`` reports (JSON)."""
    sac: str = "docs/results/sb3/sac_supervised.json"
    """The SB3 learner's own report, the reference."""
    runs: tuple[str, ...] = ()
    """Folders holding each fixrl policy's exported run folder, by its name."""
    greedy_step: PositiveInt = 10_000
    """The env step whose greedy e_p the table gives."""
    out: str = "docs/results/sb3/fixrl_10k_levers"
    """Folder for report.json and report.md."""


def case_of(name: str) -> tuple[str, int]:
    """``NAME_s<k>`` -> (NAME, k); ``s<k>`` -> ('default', k)."""
    match = SEED.match(name)
    if match is None:
        raise ValueError(f"policy {name!r} is not named NAME_s<seed> or s<seed>")
    return match["case"] or "default", int(match["seed"])


def greedy_at(folders: list[Path], name: str, step: int) -> float | None:
    """The greedy e_p logged at ``step`` in the exported run ``name`` (None: none)."""
    for folder in folders:
        steps, values = read_greedy_curve(folder / name)
        if steps.size:
            hit = np.flatnonzero(steps == step)
            return float(values[hit[0]]) if hit.size else None
    return None


def report(a: Options) -> dict:
    sac = json.loads(Path(a.sac).read_text())
    algo = sac["algo"]
    reference = {s: sac["final_e_p_px"][s][algo]["mean"] for s in SETS}
    folders = [Path(r) for r in a.runs]
    policies: dict[str, dict] = {}  # name -> its summary and episodes per set
    episodes_per_set = set()
    for path in a.side:
        side = json.loads(Path(path).read_text())
        episodes_per_set.add(side["eval_episodes_per_set"])
        if not all(side["placements_match"].values()):
            raise ValueError(f"{path}: its placements differ from SB3's")
        for name in side["fixrl"]:
            if name in policies:
                raise ValueError(f"policy {name!r} is in two reports")
            key = f"fixrl_{name}"
            policies[name] = {
                "mean": {s: side["final_e_p_px"][s][key]["mean"] for s in SETS},
                "errors": {
                    s: np.asarray(side["errors_px"][s][key])
                    for s in SETS
                    if key in side.get("errors_px", {}).get(s, {})
                },
                "greedy": greedy_at(folders, name, a.greedy_step),
            }
    cases: dict[str, list[tuple[int, str]]] = {}
    for name in policies:
        case, seed = case_of(name)
        cases.setdefault(case, []).append((seed, name))
    out = {
        "reference": {"algo": algo, "mean": reference, "file": a.sac},
        "eval_episodes_per_set": sorted(episodes_per_set),
        "cases": {},
    }
    for case, members in cases.items():
        members.sort()
        names = [n for _, n in members]
        entry = {
            "seeds": [s for s, _ in members],
            "policies": names,
            "greedy_px": [policies[n]["greedy"] for n in names],
        }
        episodes = all(set(policies[n]["errors"]) == set(SETS) for n in names)
        boot = (
            bootstrap_means(
                {case: names},
                errors=lambda n, s: policies[n]["errors"][s],
            )
            if episodes
            else None
        )
        for s in SETS:
            per_seed = [policies[n]["mean"][s] for n in names]
            mean = float(np.mean(per_seed))
            row = {
                "per_seed": per_seed,
                "mean": mean,
                "ratio_to_reference": mean / reference[s],
                "ci": None,
                "ratio_ci": None,
            }
            if boot is not None:
                lo, hi = percentile_interval(boot[s][case])
                row["ci"] = [lo, hi]
                row["ratio_ci"] = [lo / reference[s], hi / reference[s]]
            entry[s] = row
        out["cases"][case] = entry
    return out


def markdown(r: dict) -> str:
    ref = r["reference"]
    episodes = " or ".join(str(n) for n in r["eval_episodes_per_set"])
    lines = [
        "# fixrl beside SB3 on the same placements",
        "",
        f"Final mean e_p (px) of Algorithm 2, {episodes} episodes per set; SB3 "
        f"{ref['algo'].upper()}: {ref['mean']['train']:.2f} / "
        f"{ref['mean']['test']:.2f} px (train / test). Brackets: 95 % bootstrap "
        "interval over seeds, then episodes (none where the report holds no "
        "episodes). Greedy: the greedy curve's e_p at the step given, per seed.",
        "",
        "| case | seeds | train | × SB3 | test | × SB3 | greedy per seed |",
        "|---|---|---|---|---|---|---|",
    ]

    def cell(row):
        ci = row["ci"]
        return f"{row['mean']:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")

    def ratio(row):
        ci = row["ratio_ci"]
        value = f"{row['ratio_to_reference']:.2f}"
        return value + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")

    for case, e in r["cases"].items():
        greedy = ", ".join("–" if g is None else f"{g:.1f}" for g in e["greedy_px"])
        seeds = ", ".join(str(s) for s in e["seeds"])
        lines.append(
            f"| {case} | {seeds} | {cell(e['train'])} | {ratio(e['train'])} | "
            f"{cell(e['test'])} | {ratio(e['test'])} | {greedy} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    a = parse(Options, argv, description=__doc__)
    try:
        r = report(a)
    except (ValueError, KeyError) as err:
        usage_error(Options, str(err))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(r, indent=2) + "\n")
    (out / "report.md").write_text(markdown(r))
    print(markdown(r))
    return r


if __name__ == "__main__":
    main()
