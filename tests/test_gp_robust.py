"""The Student-t option of the GP fit (beyond the paper): impulses do not pull f."""

import pytest
import torch
from test_gp_filter import PX_PER_RAD, as_transitions, synthetic_stream

from fixrl import keys
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.gp_fit import fit_detection_change_gp, interpolate_grid

N, IMPULSES = 600, 0.1  # more impulses than the paper's ~3 %, to make the bias plain
FAST = dict(iterations=50, n_hyper=200)


def _bias(likelihood: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean error of f against the impulse-free line, per camera; and sigma^2."""
    x, y, _ = synthetic_stream(N, seed=1, impulse_rate=IMPULSES)
    fit = fit_detection_change_gp(x, y, likelihood=likelihood, **FAST)
    grid = torch.linspace(0.01, 0.16, 50)
    f = interpolate_grid(fit.grid_mean, torch.tensor(fit.grid_hi), grid)
    return (f - PX_PER_RAD * grid[:, None]).mean(0), fit.noise


def test_student_t_mean_is_not_pulled_by_impulses():
    """Gaussian: f pulled up by the impulses; Student-t: < 0.5 px off, sigma ~ 1.5."""
    gaussian, _ = _bias("gaussian")
    robust, sigma2 = _bias("student_t")
    assert (gaussian > 1.5).all(), gaussian
    assert (robust.abs() < 0.5).all(), robust
    assert torch.allclose(sigma2.sqrt(), torch.full((2,), 1.5), rtol=0.3), sigma2


def test_filter_with_student_t_flags_the_planted_impulses():
    """GPOutlierFilter(likelihood='student_t') fits and flags most planted impulses."""
    x, y, impulse = synthetic_stream(2 * N, seed=2, impulse_rate=IMPULSES)
    filt = GPOutlierFilter(n_gp=N, likelihood="student_t", **FAST)
    inlier = filt(as_transitions(x, y))["next", keys.INLIER].squeeze(-1)[N:]
    planted = impulse[N:]
    assert bool(filt.fitted)
    assert (~inlier[planted]).float().mean() > 0.9
    assert inlier[~planted].float().mean() > 0.98


def test_unknown_likelihood_names_the_choices():
    """A likelihood other than gaussian/student_t is refused, naming the choices."""
    with pytest.raises(ValueError, match="student_t"):
        GPOutlierFilter(likelihood="laplace")
    with pytest.raises(ValueError, match="student_t"):
        fit_detection_change_gp(torch.rand(20), torch.rand(20, 2), likelihood="cauchy")
