"""``GPOutlierFilter``: the impulse-noise filter of SII-C3 (Algorithm 1, lines 3, 16).

cond = (t < N_gp) or (|Delta Det - f(||Delta q||_2)| < th): every transition is kept
while fewer than N_gp have been seen; after the N_gp-th the GP f is fitted once
(line 16) and from then on a transition is an inlier iff, for *every* camera, its
Delta Det is within th px of f. The decision is the boolean key ``inlier``; the
filtered replay buffer (``fixrl.ddpg.replay``) drops the rest before storage.

Beyond the paper, the two-step test (``two_step=True``): an isolated impulse in the
detection at t makes both Delta Det(t-1 -> t) and Delta Det(t -> t+1) contradict the
move, but only the first transition's reward (eq. 7 at t) read it. Per camera, a
jump of t -> t+1 is excused when that camera jumped on t-1 -> t too and its
detections at t-1 and t+1 agree with the move between them (|Delta Det_2 -
f(||Delta q_2||)| < th, the same f): the outlier was its detection at t alone. A
transition is kept when every camera is within th or excused. Without the test the
filter drops both transitions around an isolated impulse, of which one has a
corrupted reward, so its precision stays near 1/2 at best. The test keeps every
transition the paper's rule keeps.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite
from torchrl.envs.transforms import Transform

from fixrl import keys
from fixrl.transforms.gp_fit import (
    LIKELIHOODS,
    fit_detection_change_gp,
    interpolate_grid,
)

N_GP = 1000  # N_gp, Table I: transitions before the GP is trained
THRESHOLD_PX = 10.0  # th, Table I, in the pixels of the 200 x 200 frame
MIN_FIT_POINTS = 10  # fewer finite transitions than this: nothing to fit on


class GPOutlierFilter(Transform):
    """Flag transitions whose detection change contradicts the executed move.

    Reads ``next[detection_change_key]`` (Delta Det per camera, px of the 200 x 200
    frame, the paper's image size, so th = 10 is the paper's number in the paper's
    pixels) and ``next[joint_step_key]`` (||Delta q||_2), written by
    :class:`~fixrl.transforms.detection_change.DetectionChange`, and writes
    ``next[inlier_key]`` (bool, shape ``(*batch, 1)``). Batches of any shape are
    processed row by row in row-major order; each row is one transition t.

    f is cached as its posterior mean on a dense grid of ||Delta q||_2 (the input is
    1-D, so a grid + linear interpolation is exact to well below a pixel and costs a
    gather, not a kernel product). A NaN Delta Det is never trained on and, once
    fitted, always rejected.

    State (all registered buffers, so ``state_dict``/``load_state_dict`` restore the
    same decisions): the training window, the fitted hyperparameters and grid, the
    fitted flag, the counters ``n_seen``, ``n_flagged`` and ``n_fits``.

    Keyword Args:
        n_gp: N_gp (Table I: 1000).
        threshold_px: th (Table I: 10 px, 200 x 200 frame).
        n_cameras: entries of Delta Det per transition.
        refit_every: refit on the latest ``n_gp`` transitions every this many
            transitions after the first fit; ``None`` (the paper) fits exactly once.
        trim_iterations: beyond the paper: after a fit, drop the training rows it
            flags and refit, this many times (0 = the paper).
        likelihood: ``"gaussian"`` (the paper) or, beyond the paper,
            ``"student_t"``: a robust fit whose mean the impulses in the training
            window do not pull (see ``fixrl.transforms.gp_fit``).
        enabled: ``False`` = pass-through (the noisy reward case): the GP is still
            fitted and ``n_flagged`` counted, but every transition is kept.
        iterations, lr: Adam steps and learning rate of the marginal-likelihood fit.
        n_grid: points of the cached grid.
        n_hyper: hyperparameters learnt on a subset of this many training points,
            the posterior conditioned on all (see ``fit_detection_change_gp``).
        impulse_key: where known impulses are flagged (``ImpulseNoise``); when
            present, the decisions are scored (``precision_recall``). None: never.
        two_step: beyond the paper, the two-step test above; needs
            ``DetectionChange(two_step=True)`` (its two-step keys in ``"next"``,
            the step before's one-step keys in the root).
        auto_fit: fit f as soon as the N_gp-th transition is recorded (inside
            the call that records it). ``False``: the caller fits when ``fit_due``
            (a training loop that shows line 16); a batch that runs past N_gp before
            the fit is then an error, so N_gp must fall on a batch boundary.
    """

    def __init__(
        self,
        *,
        n_gp: int = N_GP,
        threshold_px: float = THRESHOLD_PX,
        n_cameras: int = 2,
        refit_every: int | None = None,
        trim_iterations: int = 0,
        likelihood: str = "gaussian",
        enabled: bool = True,
        iterations: int = 100,
        lr: float = 0.1,
        n_grid: int = 512,
        n_hyper: int | None = 256,
        auto_fit: bool = True,
        two_step: bool = False,
        detection_change_key: NestedKey = keys.DETECTION_CHANGE_PX,
        joint_step_key: NestedKey = keys.JOINT_STEP_NORM,
        inlier_key: NestedKey = keys.INLIER,
        impulse_key: NestedKey | None = keys.IMPULSE,
        two_step_change_key: NestedKey = keys.DETECTION_CHANGE_2_PX,
        two_step_norm_key: NestedKey = keys.JOINT_STEP_NORM_2,
    ):
        if n_gp < MIN_FIT_POINTS:
            raise ValueError(f"n_gp must be >= {MIN_FIT_POINTS}, got {n_gp}")
        if not threshold_px > 0:
            raise ValueError(f"threshold_px must be > 0 px, got {threshold_px}")
        if refit_every is not None and refit_every < 1:
            raise ValueError(f"refit_every must be None or >= 1, got {refit_every}")
        if trim_iterations < 0:
            raise ValueError(f"trim_iterations must be >= 0, got {trim_iterations}")
        if likelihood not in LIKELIHOODS:
            raise ValueError(
                f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}"
            )
        super().__init__(
            in_keys=[detection_change_key, joint_step_key], out_keys=[inlier_key]
        )
        self.n_gp, self.threshold_px, self.n_cameras = n_gp, threshold_px, n_cameras
        self.refit_every, self.trim_iterations = refit_every, trim_iterations
        self.likelihood, self.enabled = likelihood, enabled
        self.auto_fit, self.two_step = auto_fit, two_step
        self.two_step_change_key = two_step_change_key
        self.two_step_norm_key = two_step_norm_key
        self.fit_kwargs = dict(
            iterations=iterations,
            lr=lr,
            n_grid=n_grid,
            n_hyper=n_hyper,
            likelihood=likelihood,
        )
        self.detection_change_key = detection_change_key
        self.joint_step_key = joint_step_key
        self.inlier_key = inlier_key
        self.impulse_key = impulse_key
        scalar = dict(dtype=torch.long)
        self.register_buffer("train_x", torch.full((n_gp, n_cameras), float("nan")))
        self.register_buffer("train_y", torch.full((n_gp, n_cameras), float("nan")))
        self.register_buffer("n_seen", torch.zeros((), **scalar))
        self.register_buffer("n_flagged", torch.zeros((), **scalar))
        self.register_buffer("n_fits", torch.zeros((), **scalar))
        # scored against known impulses (ImpulseNoise), among the judged transitions
        self.register_buffer("n_impulses", torch.zeros((), **scalar))
        self.register_buffer("n_caught", torch.zeros((), **scalar))
        self.register_buffer("last_fit_at", torch.zeros((), **scalar))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        self.register_buffer("grid_mean", torch.zeros(n_grid, n_cameras))
        self.register_buffer("grid_hi", torch.ones(()))
        for name in ("lengthscale", "outputscale", "noise", "mean_constant"):
            self.register_buffer(name, torch.full((n_cameras,), float("nan")))

    # -- the model ----------------------------------------------------------------
    def predict(self, joint_step: torch.Tensor) -> torch.Tensor:
        """f(||Delta q||_2) per camera, (m,) or (m, n_cameras) -> (m, n_cameras) px."""
        if not bool(self.fitted):
            raise RuntimeError(
                f"the GP is fitted after n_gp={self.n_gp} transitions, "
                f"only {int(self.n_seen)} seen so far"
            )
        return interpolate_grid(self.grid_mean, self.grid_hi, joint_step)

    def residual(self, change: torch.Tensor, joint_step: torch.Tensor) -> torch.Tensor:
        """|Delta Det - f(||Delta q||_2)|, (m, n_cameras) px."""
        return (change - self.predict(joint_step)).abs()

    def within(self, change: torch.Tensor, joint_step: torch.Tensor) -> torch.Tensor:
        """cond's test per camera, (m, n_cameras): within th of f (NaN: not)."""
        return self.residual(change, joint_step) < self.threshold_px

    def jumps(self, next_tensordict: TensorDictBase) -> torch.Tensor:
        """Per camera, the transitions whose Delta Det contradicts the move (cond's
        test failed), (m, n_cameras) bool over the flat batch; none before the fit.
        Reads the keys ``_filter`` reads, records and counts nothing (an adaptive
        background's ``adapt_hold`` asks it)."""
        change = next_tensordict.get(self.detection_change_key)
        change = change.reshape(-1, self.n_cameras).float()
        if not bool(self.fitted):
            return torch.zeros(change.shape, dtype=torch.bool)
        step = next_tensordict.get(self.joint_step_key)
        step = step.reshape(change.shape[0], -1).float().expand(-1, self.n_cameras)
        return ~self.within(change, step)

    def precision_recall(self) -> tuple[float, float]:
        """Of the judged transitions: the share of flagged ones that were impulses,
        and of impulses that were flagged (NaN when there are none)."""
        flagged, impulses = int(self.n_flagged), int(self.n_impulses)
        caught = int(self.n_caught)
        return (
            caught / flagged if flagged else float("nan"),
            caught / impulses if impulses else float("nan"),
        )

    @property
    def fit_due(self) -> bool:
        """N_gp transitions are recorded and f is not fitted yet (line 16 is due)."""
        return not bool(self.fitted) and int(self.n_seen) >= self.n_gp

    def fit(self) -> None:
        """Alg. 1, line 16: train f on the finite transitions of the window."""
        x, y = self.train_x, self.train_y
        keep = torch.isfinite(x).all(-1) & torch.isfinite(y).all(-1)
        if int(keep.sum()) < MIN_FIT_POINTS:
            raise RuntimeError(
                f"only {int(keep.sum())} finite transitions among the "
                f"{self.n_gp} of the window: check the detection keys"
            )
        for i in range(self.trim_iterations + 1):
            self._install(fit_detection_change_gp(x[keep], y[keep], **self.fit_kwargs))
            if i == self.trim_iterations:
                break
            # beyond the paper: drop the rows the current fit flags, then refit
            f = interpolate_grid(self.grid_mean, self.grid_hi, x)
            inlier = ((y - f).abs() < self.threshold_px).all(-1) & keep
            if int(inlier.sum()) < MIN_FIT_POINTS or bool((inlier == keep).all()):
                break
            keep = inlier
        self.fitted.fill_(True)
        self.n_fits.add_(1)
        self.last_fit_at.copy_(self.n_seen)

    def _install(self, result) -> None:
        self.grid_mean.copy_(result.grid_mean)
        self.grid_hi.fill_(result.grid_hi)
        for name in ("lengthscale", "outputscale", "noise", "mean_constant"):
            getattr(self, name).copy_(getattr(result, name))

    # -- streaming ----------------------------------------------------------------
    def _record(self, x: torch.Tensor, y: torch.Tensor) -> None:
        """Write rows into the circular training window (latest n_gp kept)."""
        x, y = x[-self.n_gp :], y[-self.n_gp :]
        pos = (self.n_seen + torch.arange(x.shape[0], device=x.device)) % self.n_gp
        self.train_x[pos] = x.to(self.train_x)
        self.train_y[pos] = y.to(self.train_y)

    def decide(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        impulse: torch.Tensor | None = None,
        two_step: tuple[torch.Tensor, ...] | None = None,
    ) -> torch.Tensor:
        """Algorithm 1, line 3, for a flat batch of transitions in time order: x the
        (m, n_cameras) joint-step norms, y the (m, n_cameras) Delta Det (px) -> (m,)
        keep. Records the first N_gp transitions (kept) for the fit of line 16.
        ``impulse`` (m,): which transitions are known impulses, to score the
        decisions (``n_impulses``, ``n_caught``; ``precision_recall``).
        ``two_step``: (x, y) of the transition before each row, then (x, y) over
        the two steps, each shaped like x: the two-step test (used when given)."""
        m = x.shape[0]
        keep = torch.ones(m, dtype=torch.bool, device=x.device)
        # before the fit: keep and record up to the N_gp-th transition, then fit
        n_before = 0 if bool(self.fitted) else min(m, self.n_gp - int(self.n_seen))
        if n_before > 0:
            self._record(x[:n_before], y[:n_before])
            self.n_seen.add_(n_before)
            if int(self.n_seen) == self.n_gp and self.auto_fit:
                self.fit()
        start = n_before
        if start < m and not bool(self.fitted):
            raise RuntimeError(
                f"{m - start} transition(s) arrived after the N_gp-th "
                f"(n_gp={self.n_gp}) before the GP was fitted: call fit() when "
                "fit_due, with n_gp a multiple of the collected batch size"
            )
        while start < m:
            # split at the refit boundaries so a refit happens exactly on schedule
            end = m
            if self.refit_every is not None:
                due = int(self.last_fit_at) + self.refit_every - int(self.n_seen)
                end = min(m, start + max(due, 1))
            rows = slice(start, end)
            truth = None if impulse is None else impulse[rows]
            pair = None if two_step is None else tuple(t[rows] for t in two_step)
            keep[rows] = self._judge(x[rows], y[rows], truth, pair)
            start = end
        return keep

    def _judge(
        self, x: torch.Tensor, y: torch.Tensor, impulse=None, two_step=None
    ) -> torch.Tensor:
        """cond after the fit; records the rows, refits when ``refit_every`` is due."""
        within = self.within(y, x)
        if two_step is not None:  # a camera whose jump was its detection at t alone
            x_before, y_before, x_2, y_2 = two_step
            within |= ~self.within(y_before, x_before) & self.within(y_2, x_2)
        inlier = within.all(-1)
        self.n_flagged.add_((~inlier).sum())
        if impulse is not None:
            self.n_impulses.add_(impulse.sum())
            self.n_caught.add_((impulse & ~inlier).sum())
        if self.refit_every is not None:
            self._record(x, y)
        self.n_seen.add_(x.shape[0])
        if (
            self.refit_every is not None
            and int(self.n_seen - self.last_fit_at) >= self.refit_every
        ):
            self.fit()
        return inlier if self.enabled else torch.ones_like(inlier)

    def _filter(
        self, next_tensordict: TensorDictBase, tensordict: TensorDictBase
    ) -> TensorDictBase:
        change = next_tensordict.get(self.detection_change_key, default=None)
        step = next_tensordict.get(self.joint_step_key, default=None)
        if change is None or step is None:
            raise KeyError(
                f"GPOutlierFilter needs {self.detection_change_key!r} and "
                f"{self.joint_step_key!r}: put DetectionChange before it"
            )
        if change.shape[-1] != self.n_cameras:
            raise ValueError(
                f"{self.detection_change_key!r} has {change.shape[-1]} "
                f"cameras, the filter was built with n_cameras="
                f"{self.n_cameras}"
            )
        batch = change.shape[:-1]

        def flat(value: torch.Tensor) -> torch.Tensor:
            return value.reshape(-1, value.shape[-1]).float().expand(-1, self.n_cameras)

        # (*batch, 1) = the paper's ||Delta q||_2; (*batch, n_cameras) = per camera
        step = flat(step)
        two_step = None
        if self.two_step:
            sources = (
                (tensordict, self.joint_step_key),
                (tensordict, self.detection_change_key),
                (next_tensordict, self.two_step_norm_key),
                (next_tensordict, self.two_step_change_key),
            )
            missing = [k for td, k in sources if td.get(k, None) is None]
            if missing:
                raise KeyError(
                    f"GPOutlierFilter(two_step=True) needs {missing}: use "
                    "DetectionChange(two_step=True) before it"
                )
            two_step = tuple(flat(td.get(k)) for td, k in sources)
        impulse = (
            None
            if self.impulse_key is None
            else next_tensordict.get(self.impulse_key, None)
        )
        if impulse is not None:  # the transition's reward read an impulse
            impulse = impulse.reshape(-1, impulse.shape[-1]).any(-1)
        with torch.no_grad():
            keep = self.decide(step, flat(change), impulse, two_step)
        next_tensordict.set(self.inlier_key, keep.reshape(*batch, 1))
        return next_tensordict

    # -- Transform hooks ------------------------------------------------------------
    def _step(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        return self._filter(next_tensordict, tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        shape = (*tensordict_reset.shape, 1)
        tensordict_reset.set(
            self.inlier_key,
            torch.ones(shape, dtype=torch.bool, device=tensordict_reset.device),
        )
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """On transitions (``"next"`` holds the t+1 keys), e.g. a recorded stream."""
        self._filter(tensordict.get("next"), tensordict)
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.inlier_key] = Categorical(
            2,
            (*observation_spec.shape, 1),
            dtype=torch.bool,
            device=observation_spec.device,
        )
        return observation_spec
