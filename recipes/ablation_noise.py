"""The paper's reward-noise comparison (SIII-C, SIII-D: Fig. 8, Table II, Fig. 9).

    python recipes/ablation_noise.py                     # 3 cases x 3 seeds, the paper
    python recipes/ablation_noise.py --preset quick      # reduced budget (stated)
    python recipes/ablation_noise.py --cases filtered paper_filter trimmed huber
    python recipes/ablation_noise.py --workers 2         # two local runs at a time
    python recipes/ablation_noise.py --ray-address auto  # Ray tasks on a cluster
    python recipes/ablation_noise.py --report-only       # aggregate what is there
    python recipes/ablation_noise.py --total-steps 20000 --batch-size 32
                                    # any other learner option is passed through

Every (case, seed) is one run of ``recipes/ddpg_filtered.py`` in its own folder
``<sweep_dir>/<case>_s<seed>``. Rerunning the same command skips the finished runs
and resumes the unfinished ones from their checkpoint. The report reads only the run
folders, wherever the runs ran. The cases are ``fixrl.experiments.cases``; the
sweep's options, plan and launch ``fixrl.experiments.ablation``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from fixrl.experiments.ablation import (
    AblationConfig,
    launch,
    parse_args,
    plan,
    validate,
)
from fixrl.experiments.impulse_report import write_impulse_report
from fixrl.experiments.report import export_run, write_report
from fixrl.training.run_folder import RunFolder

LEARNER = Path(__file__).resolve().parent / "ddpg_filtered.py"


def main(cfg: AblationConfig) -> dict:
    validate(cfg)  # also a config built in Python, not parsed
    sweep = Path(cfg.sweep_dir)
    sweep.mkdir(parents=True, exist_ok=True)
    print(json.dumps(dataclasses.asdict(cfg), indent=2))
    (sweep / "ablation_config.json").write_text(
        json.dumps(dataclasses.asdict(cfg), indent=2) + "\n"
    )

    # 1. plan: which runs are finished, which resume, which start
    runs = plan(cfg)

    # 2. run the unfinished ones (each a learner subprocess, locally or on Ray)
    results = [] if cfg.report_only else launch(cfg, runs, LEARNER)
    failed = [r["name"] for r in results if r["returncode"] != 0]

    # 3. aggregate whatever is finished: Fig. 8, Table II, Fig. 9, the findings
    report_dir = Path(cfg.report_dir or sweep / "report")
    by_case = {case: [r.run_dir for r in runs if r.case == case] for case in cfg.cases}
    summary = write_report(
        report_dir,
        by_case,
        smoothing=cfg.smoothing,
        reach_px=cfg.reach_px,
        oracle_placements=cfg.oracle_placements,
    )
    study = write_impulse_report(report_dir, [r.run_dir for r in runs])

    # 4. copy the finished runs' report inputs and logs, e.g. into docs/results/
    if cfg.export_dir:
        for run in runs:  # a run that is its own copy (or linked to it) stays
            if RunFolder(run.run_dir).finished():
                export_run(run.run_dir, Path(cfg.export_dir))
    print(
        f"[ablation] report: {report_dir / 'report.md'}"
        + (f" and {report_dir / 'impulse_study.md'}" if study else "")
        + (f"; failed: {', '.join(failed)} (see their train.log)" if failed else "")
    )
    return {
        "launched": [r["name"] for r in results],
        "failed": failed,
        "skipped": [r.run_dir.name for r in runs if r.action == "done"],
        **summary,
    }


if __name__ == "__main__":
    main(parse_args(description=__doc__))
