"""studies/reward_noise_shape.py: isolated impulses scale the expected reward by
1 - rho (the measured explanation of the controlled study), the detector's noise does
not (its committed exploration stream)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "studies"))
STREAM = ROOT / "docs" / "results" / "filter_report" / "stream" / "stream.npz"

import reward_noise_shape as shape  # noqa: E402


@pytest.mark.parametrize("rate", [0.03, 0.3])
def test_isolated_impulses_make_the_expected_reward_affine_with_slope_1_minus_rate(
    rate,
):
    g = np.random.default_rng(0)
    projection = g.uniform(0, 200, size=(20_000, 2, 2))
    truth = shape.rewards(projection)
    noisy = shape.rewards(shape.with_impulses(projection, rate, seed=1))
    changed = (noisy != truth).mean()
    assert abs(changed - rate) < 0.01  # ImpulseNoise's rate, both cameras
    edges = np.linspace(-1, 1, 11)
    fit = shape.shape(truth.ravel(), noisy.ravel(), edges)
    assert abs(fit["slope"] - (1 - rate)) < 0.02
    # the intercept is rho * E[r_imp], the mean reward of a uniform point
    assert abs(fit["intercept"] - rate * shape.uniform_point_reward()) < 0.02


def _script(*args: str) -> subprocess.CompletedProcess:
    script = ROOT / "studies" / "reward_noise_shape.py"
    return subprocess.run(
        [sys.executable, str(script), *args], capture_output=True, text=True
    )


def test_script_on_the_committed_stream(tmp_path):
    out = tmp_path / "shape"
    run = _script("--stream", str(STREAM), "--rates", "0.1", "--out", str(out))
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads((out / "reward_shape.json").read_text())
    sources = result["sources"]
    assert abs(sources["impulse10"]["all"]["slope"] - 0.9) < 0.05
    detector = sources["detector"]["per_object"]
    assert detector["red_cylinder"]["slope"] > 0.9  # a well-seen object
    assert (
        detector["pink_sphere"]["slope"] < 0.5
    )  # the detector's state-dependent error
    assert 0 < result["filter"]["kept"] < result["filter"]["scored"]
    assert (out / "reward_shape.png").stat().st_size > 0


def test_missing_stream_is_a_clear_error(tmp_path):
    run = _script("--stream", str(tmp_path / "none.npz"))
    assert run.returncode != 0
    assert "no stream at" in run.stderr
