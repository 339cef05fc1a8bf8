"""Fit of Delta Det = f(||Delta q||_2) with a gpytorch exact GP (SII-C3, Alg. 1 l. 16).

One independent GP per camera, as a single batched gpytorch model
(``batch_shape = (n_cameras,)``): the two cameras share the input but not the output,
and a left camera only moves with J1 and J3, the right one with J2 and J3, so their f
may differ. Batching fits both in one set of Adam steps.

Beyond the paper, ``likelihood="student_t"`` makes the fit robust to the impulses in
its own training window (a Gaussian mean is pulled towards them): the Gaussian fit
gives the hyperparameters, then the posterior mean under Student-t noise is found by
iteratively reweighted Gaussian fits (EM for the t likelihood as a scale mixture of
Gaussians, i.e. a Student-t M-estimator), each an exact GP with per-point noise
sigma^2 / w_i (gpytorch ``FixedNoiseGaussianLikelihood``). gpytorch's own
``StudentTLikelihood`` needs variational inference (an ``ApproximateGP``): slower,
stochastic, and more code for a 1-D regression whose mean is all the filter reads.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal, get_args

import gpytorch
import torch

# gpytorch switches from Cholesky to CG/Lanczos above 800 points by default; N_gp =
# 1000 is small enough for an exact Cholesky, which is faster and deterministic here.
MAX_CHOLESKY_SIZE = 4096
GPLikelihood = Literal["gaussian", "student_t"]
LIKELIHOODS: tuple[str, ...] = get_args(GPLikelihood)
STUDENT_T_DF = 4.0  # nu: heavy tails that still give a finite variance
ROBUST_ITERATIONS = 10  # reweighting steps; the weights settle in a handful here


@contextmanager
def _one_thread():
    """Run the fit on one intra-op thread, then restore the setting.

    The matrices are small (<= 1000 x 1000): on the shared 2-core CPU two threads made
    the same fit 10x slower (1.4 s vs 19 s median) by oversubscription.
    """
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


@dataclass(frozen=True)
class GPFitResult:
    """Fitted hyperparameters (in data units) and the posterior mean on a grid."""

    grid_mean: torch.Tensor  # (n_grid, n_cameras) px, f on linspace(0, grid_hi, n_grid)
    grid_hi: float  # rad, the largest training ||Delta q||_2
    lengthscale: torch.Tensor  # (n_cameras,) rad
    outputscale: torch.Tensor  # (n_cameras,) px^2
    noise: torch.Tensor  # (n_cameras,) px^2
    mean_constant: torch.Tensor  # (n_cameras,) px


class _BatchedExactGP(gpytorch.models.ExactGP):
    """Constant mean + ScaleKernel(RBF) (squared exponential), one GP per camera."""

    def __init__(self, x, y, likelihood, n_cameras: int):
        super().__init__(x, y, likelihood)
        batch = torch.Size([n_cameras])
        self.mean_module = gpytorch.means.ConstantMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(batch_shape=batch), batch_shape=batch
        )

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(
            self.mean_module(x), self.covar_module(x)
        )


def fit_detection_change_gp(
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    iterations: int = 100,
    lr: float = 0.1,
    n_grid: int = 512,
    n_hyper: int | None = 256,
    seed: int = 0,
    likelihood: str = "gaussian",
    df: float = STUDENT_T_DF,
) -> GPFitResult:
    """Fit f per camera by maximising the exact marginal likelihood with Adam.

    Args:
        x: (n,) ||Delta q||_2 of the training transitions (finite), or (n, n_cameras)
            for a per-camera input (see ``DetectionChange(camera_joints=...)``).
        y: (n, n_cameras) Delta Det of the same transitions (finite).
        iterations: Adam steps (a modest number: the fit must stay <= 10 s).
        lr: Adam learning rate.
        n_grid: points of the dense grid the posterior mean is cached on.
        n_hyper: the hyperparameters are learnt on a random subset of this many
            points (``None``: all); the posterior is then conditioned on *all* of
            them. The marginal likelihood costs O(n^3) per Adam step: 1000 points
            took 0.1-0.5 s a step on the shared 2-core CPU (5-50 s a fit), 256 points
            a few ms, and three hyperparameters per camera need far fewer points.
        seed: seed of the subset draw (the fit is deterministic).
        likelihood: ``"gaussian"`` (the paper) or ``"student_t"`` (robust mean,
            see the module docstring); ``noise`` is then the t scale sigma^2.
        df: degrees of freedom nu of the Student-t likelihood.
    """
    if likelihood not in LIKELIHOODS:
        raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}")
    if not df > 0:
        raise ValueError(f"df must be > 0, got {df}")
    if x.ndim == 1:
        x = x.unsqueeze(-1)
    if y.ndim != 2 or x.shape[0] != y.shape[0] or x.shape[1] not in (1, y.shape[1]):
        raise ValueError(
            f"need x (n,) or (n, n_cameras) and y (n, n_cameras), got "
            f"{tuple(x.shape)} and {tuple(y.shape)}"
        )
    if x.shape[0] < 2:
        raise ValueError(f"need at least 2 finite transitions to fit, got {x.shape[0]}")
    n_cam = y.shape[1]
    x, y = x.expand(-1, n_cam).double(), y.double()
    # standardise both sides so the default priors/initial values are sensible
    x_scale = x.std().clamp_min(1e-6)
    y_mean, y_std = y.mean(0), y.std(0).clamp_min(1e-6)
    xs = (x / x_scale).T.unsqueeze(-1).contiguous()  # (n_cam, n, 1)
    ys = ((y - y_mean) / y_std).T.contiguous()
    sub = torch.arange(x.shape[0])
    if n_hyper is not None and n_hyper < x.shape[0]:
        gen = torch.Generator().manual_seed(seed)
        sub = torch.randperm(x.shape[0], generator=gen)[:n_hyper]
    batch = torch.Size([n_cam])
    gaussian = gpytorch.likelihoods.GaussianLikelihood(batch_shape=batch)
    model = _BatchedExactGP(xs[:, sub], ys[:, sub], gaussian, n_cam).double()
    model.train()
    gaussian.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(gaussian, model)
    # enable_grad: the filter decides under no_grad, and fits from inside that call
    with (
        gpytorch.settings.max_cholesky_size(MAX_CHOLESKY_SIZE),
        torch.enable_grad(),
        _one_thread(),
    ):
        for _ in range(iterations):
            optimizer.zero_grad()
            loss = -mll(model(xs[:, sub]), ys[:, sub]).sum()
            loss.backward()
            optimizer.step()
        model.set_train_data(xs, ys, strict=False)  # condition on all points
        model.eval()
        gaussian.eval()
        grid_hi = float(x.max())
        grid = torch.linspace(0.0, grid_hi, n_grid, dtype=torch.float64) / x_scale
        grid = grid.unsqueeze(-1).expand(n_cam, -1, 1)
        noise = gaussian.noise.detach().reshape(n_cam)
        if likelihood == "student_t":
            mean, noise = _student_t_mean(model, xs, ys, grid, df)
        else:
            with torch.no_grad(), gpytorch.settings.fast_pred_var():
                mean = model(grid).mean  # (n_cam, n_grid), standardised
    kernel = model.covar_module
    return GPFitResult(
        grid_mean=(mean.T * y_std + y_mean).float(),
        grid_hi=grid_hi,
        lengthscale=(kernel.base_kernel.lengthscale.reshape(n_cam) * x_scale)
        .detach()
        .float(),
        outputscale=(kernel.outputscale.reshape(n_cam) * y_std**2).detach().float(),
        noise=(noise * y_std**2).float(),
        mean_constant=(model.mean_module.constant.reshape(n_cam) * y_std + y_mean)
        .detach()
        .float(),
    )


def _student_t_mean(
    model: _BatchedExactGP,
    xs: torch.Tensor,
    ys: torch.Tensor,
    grid: torch.Tensor,
    df: float,
    iterations: int = ROBUST_ITERATIONS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Posterior mean on ``grid`` under y_i = f(x_i) + t_nu(0, sigma^2) noise.

    EM with the kernel of the fitted Gaussian ``model`` held fixed: E-step weights
    w_i = (nu + 1) / (nu + r_i^2 / sigma^2) from the residuals r_i = y_i - f(x_i);
    M-step sigma^2 = mean(w_i r_i^2) and f = the exact GP mean with noise
    sigma^2 / w_i per point. An impulse (large r_i) gets a small weight, i.e. a large
    noise, and stops pulling f. Returns (mean (n_cam, n_grid), sigma^2 (n_cam,)),
    standardised units.
    """
    n_cam, n = ys.shape
    sigma2 = model.likelihood.noise.detach().reshape(n_cam, 1)
    weights = torch.ones_like(ys)
    lik = gpytorch.likelihoods.FixedNoiseGaussianLikelihood(
        noise=(sigma2 / weights).clone(), batch_shape=torch.Size([n_cam])
    ).double()
    robust = _BatchedExactGP(xs, ys, lik, n_cam).double()
    robust.mean_module.load_state_dict(model.mean_module.state_dict())
    robust.covar_module.load_state_dict(model.covar_module.state_dict())
    robust.eval()
    lik.eval()
    points = torch.cat([xs, grid], dim=1)  # the training points and the grid at once
    for i in range(iterations + 1):
        with torch.no_grad(), gpytorch.settings.skip_posterior_variances():
            f = robust(points).mean
        if i == iterations:
            break
        r2 = (ys - f[:, :n]) ** 2
        weights = (df + 1.0) / (df + r2 / sigma2)
        sigma2 = (weights * r2).mean(-1, keepdim=True).clamp_min(1e-8)
        lik.noise = sigma2 / weights
        robust.set_train_data(xs, ys, strict=False)  # drops the cached solve
    return f[:, n:], sigma2.reshape(n_cam)


def interpolate_grid(
    grid_mean: torch.Tensor, grid_hi: torch.Tensor, x: torch.Tensor
) -> torch.Tensor:
    """f(x) by linear interpolation of the cached grid, clamped at its ends.

    Args:
        grid_mean: (n_grid, n_cameras) posterior mean on linspace(0, grid_hi, n_grid).
        grid_hi: scalar, the grid's upper end.
        x: (m,) or (m, n_cameras) inputs; beyond the grid the edge value is used (a
            GP mean would decay to the constant mean, which is wrong for larger moves).
    Returns: (m, n_cameras)
    """
    n_grid, n_cam = grid_mean.shape
    if x.ndim == 1:
        x = x.unsqueeze(-1)
    pos = (x / grid_hi.clamp_min(1e-12) * (n_grid - 1)).clamp(0, n_grid - 1)
    pos = torch.nan_to_num(pos, nan=0.0).expand(-1, n_cam)
    lo = pos.floor().long().clamp(max=n_grid - 2)
    w = pos - lo
    cam = torch.arange(n_cam, device=x.device)
    return grid_mean[lo, cam] * (1 - w) + grid_mean[lo + 1, cam] * w
