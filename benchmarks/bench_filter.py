"""Cost of the GP outlier filter (SII-C3): the fit at N_gp and the per-transition test.

    python benchmarks/bench_filter.py [--repeats 5] [--n-gp 1000] [--threads 1]

Prints one JSON line: the GP fit time on ``n_gp`` points (median over repeats, the
whole ``GPOutlierFilter.fit``), and the per-transition overhead of ``DetectionChange``
+ ``GPOutlierFilter`` once fitted, for one transition per call (the env-step path,
batch ``[]``) and for a batch of 1000 (a collector batch / replay data), in ms.
Targets: fit <= 10 s, overhead <= 0.2 ms per transition.
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass

import torch
from tensordict import TensorDict

from fixrl import keys
from fixrl.cli import parse
from fixrl.options import NonNegativeInt, PositiveInt
from fixrl.transforms.detection_change import CAMERA_JOINTS, DetectionChange
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.gp_fit import GPLikelihood

PX_PER_RAD = 190.0  # about the focal length of the 200 x 200 cameras


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_filter.py``."""

    repeats: PositiveInt = 5
    """Repeats of each measurement (median)."""
    n_gp: PositiveInt = 1000
    """N_gp: transitions the GP is fitted on."""
    threads: PositiveInt = 1
    """torch threads."""
    seed: NonNegativeInt = 0
    """Seed of the random transitions."""
    likelihood: GPLikelihood = "gaussian"
    """GP likelihood: 'gaussian' (the paper's) or 'student_t' (robust fit)."""
    per_camera: bool = False
    """Each camera's own joints' step (the learner's default)."""


def transitions(n: int, gen: torch.Generator) -> TensorDict:
    """n random transitions with detections that follow the joints (+ 3 % impulses)."""
    q0 = torch.rand(n, 3, generator=gen)
    dq = (torch.rand(n, 3, generator=gen) * 2 - 1) * 0.1
    d0 = torch.rand(n, 2, 2, generator=gen) * 200
    move = PX_PER_RAD * torch.stack([dq[:, [0, 2]], dq[:, [1, 2]]], 1)
    d1 = d0 + move + torch.randn(n, 2, 2, generator=gen)
    impulse = torch.rand(n, generator=gen) < 0.03
    d1[impulse] += 60.0

    def state(q, d):
        return {
            keys.JOINTS: q,
            keys.DETECTION_LEFT: d[:, 0],
            keys.DETECTION_RIGHT: d[:, 1],
        }

    return TensorDict({**state(q0, d0), "next": state(q0 + dq, d1)}, [n]).squeeze(0)


def median_s(fn, repeats: int, inner: int = 1) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - start) / inner)
    return statistics.median(times)


def main() -> None:
    a = parse(Options, description=__doc__)
    torch.set_num_threads(a.threads)
    gen = torch.Generator().manual_seed(a.seed)
    change = DetectionChange(camera_joints=CAMERA_JOINTS if a.per_camera else None)
    filt = GPOutlierFilter(n_gp=a.n_gp, likelihood=a.likelihood)
    filt(change(transitions(a.n_gp, gen)))  # fills the window and fits once
    fit_s = median_s(filt.fit, a.repeats)

    def both(td):  # what an env step adds: Delta Det, ||Delta q||, the test
        filt._step(td, change._step(td, td.get("next")))

    single = transitions(1, gen)
    batch = transitions(1000, gen)
    single_ms = 1e3 * median_s(lambda: both(single), a.repeats, inner=500)
    filter_only_ms = 1e3 * median_s(
        lambda: filt._step(single, single.get("next")), a.repeats, inner=500
    )
    batch_ms = 1e3 * median_s(lambda: both(batch), a.repeats, inner=20) / 1000
    print(
        json.dumps(
            {
                "n_gp": a.n_gp,
                "threads": a.threads,
                "repeats": a.repeats,
                "gp_fit_s": round(fit_s, 3),
                "overhead_ms_per_transition_single": round(single_ms, 4),
                "filter_only_ms_single": round(filter_only_ms, 4),
                "overhead_ms_per_transition_batch1000": round(batch_ms, 5),
                "lengthscale_rad": filt.lengthscale.tolist(),
                "noise_px2": filt.noise.tolist(),
                "targets": {"gp_fit_s": 10.0, "overhead_ms_per_transition": 0.2},
            }
        )
    )


if __name__ == "__main__":
    main()
