"""An adaptive background model (beyond the paper, its own future work, SIV).

The paper's autoencoders learn the empty table once; a change of light or a moved
object afterwards is an anomaly everywhere, and the reward degrades. Adapting them
online meets the difficulty the paper names: "during learning, the object is in the
environment", so a plain update would learn the target as background. Here:

- ``blob_keep``: the pixels far from the detected object, per frame. The detection's
  blob (a disc around it) is left out of the reconstruction loss
  (``masked_reconstruction_loss``), so the target is never learned; what persists
  across episodes (the light, a moved distractor) is in every frame's kept pixels
  and is learned.
- ``HeldCentres`` (optional): through a detection's jump, the disc stays where the
  target was, so that what the detection jumped to (a distractor the autoencoders
  do not know) is learned instead of masked for good.
- ``trim_keep`` (optional): also leaves out each frame's most anomalous pixels, so
  that a target the detection missed (a policy that lost it, a detector the change
  broke) stays out of the loss too.
- ``DriftSignal``: the mean reconstruction error outside the blob, smoothed, against
  its level on the pretraining images (the empty scene's error at each frame's own
  pose, from the background floor's maps) or on the run's first frames (the
  default). It rises when the scene changes under the autoencoders; on an unchanged
  scene it starts above 1 and falls as they adapt (docs/results/changing_scene/).
- ``OnlineAdapter``: a ring buffer of recent frames with their keep masks, and a few
  Adam steps on the masked loss every ``every`` observed frames; its ``state_dict``
  holds the weights, the optimizer, the buffer and its generator, so a checkpointed
  run resumes it exactly. With ``overlap`` the steps run on a second thread, on a
  copy of the autoencoders that the detector's take over at the next round: the
  detector sees each round's result one round later, and the training loop does
  not wait for it.
- ``FloorFollower``: the background floor (``fixrl.transforms.background``) follows
  the adapted autoencoders. The empty scene cannot be seen again (the object is in
  every frame), so each frame's error outside the blob is folded into the floor view
  of its nearest grid pose, an exponential average per pixel; the blob's pixels keep
  their floor.
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Sequence

import torch
from torch import nn

from fixrl.models.stacked import match_layout
from fixrl.transforms.background import BackgroundErrors


def blob_keep(size: int, centres: torch.Tensor, radius: float) -> torch.Tensor:
    """(N, S, S) bool: True where a pixel of an S x S image is farther than
    ``radius`` (px of that image) from its frame's centre ``centres`` (N, 2) (u, v)."""
    axis = torch.arange(size, dtype=torch.float32) + 0.5
    v, u = torch.meshgrid(axis, axis, indexing="ij")
    du = u - centres[:, 0, None, None]
    dv = v - centres[:, 1, None, None]
    return du.square() + dv.square() > radius**2


def trim_keep(residual: torch.Tensor, keep: torch.Tensor, fraction: float):
    """(N, S, S) keep mask, less each frame's round(``fraction`` x S^2) pixels with
    the largest ``residual`` (N, S, S) (the error the empty scene does not explain):
    the target is the most anomalous thing in its frame, wherever the detection
    put the disc. No pixel to leave out returns ``keep`` itself."""
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"trim fraction must be in [0, 1), got {fraction}")
    flat = residual.reshape(residual.shape[0], -1)
    k = int(round(fraction * flat.shape[-1]))
    if k == 0:
        return keep
    out = keep.reshape(flat.shape).clone()
    out.scatter_(-1, flat.topk(k, dim=-1).indices, False)
    return out.reshape(keep.shape)


def masked_reconstruction_loss(
    image: torch.Tensor, reconstruction: torch.Tensor, keep: torch.Tensor
) -> torch.Tensor:
    """Mean over kept pixels of sum_c (I_c - I_hat_c)^2: (N, C, S, S) images and
    reconstructions, (N, S, S) keep mask. A masked pixel adds nothing to the loss and
    so nothing to the gradient."""
    squared = (image - reconstruction).square().sum(-3)
    kept = keep.to(squared.dtype)
    return (squared * kept).sum() / kept.sum().clamp(min=1.0)


class HeldCentres:
    """Where the disc goes through a detection's jump (``adapt_hold``).

    A detection that jumps further than the move explains (the GP filter's test of
    Algorithm 1 fails for that camera) has most likely left the target for
    something the autoencoders have not learned, e.g. a distractor moved since
    pretraining; while it stays there, masking the disc around it keeps that thing
    out of the loss for good, and the detector stays locked on it. Here, per
    camera, the disc stays at the detection before the jump (where the target was)
    until the detection comes back within ``release_px`` of it or the episode
    ends; what the detection jumped to stays in the loss and is learned. An
    episode whose detection was wrong from its first frame has no jump, and
    nothing changes for it."""

    def __init__(self, cameras: int, release_px: float):
        if not release_px > 0:
            raise ValueError(f"HeldCentres needs release_px > 0, got {release_px}")
        self.release_px = release_px
        self.held = torch.full((cameras, 2), float("nan"))
        self.last_done = True  # the first transition starts an episode
        self.held_frames = 0  # frames whose disc was held, for the logs

    def centres(
        self,
        before: torch.Tensor,
        after: torch.Tensor,
        jumps: torch.Tensor,
        done: torch.Tensor,
    ) -> torch.Tensor:
        """(cameras, N, 2) detections before and after N transitions in time order,
        (cameras, N) jumps, (N,) episode ends -> (cameras, N, 2) the discs' centres
        for the frames after."""
        out = after.clone()
        for t in range(after.shape[1]):
            if self.last_done:
                self.held.fill_(float("nan"))
            self.last_done = bool(done[t])
            for c in range(after.shape[0]):
                held = self.held[c]
                if torch.isnan(held).any():
                    if jumps[c, t]:
                        self.held[c] = before[c, t]
                        out[c, t] = before[c, t]
                        self.held_frames += 1
                elif (after[c, t] - held).norm() < self.release_px:
                    self.held[c] = float("nan")
                else:
                    out[c, t] = held
                    self.held_frames += 1
        return out

    def state_dict(self) -> dict:
        return {
            "held": self.held.clone(),
            "last_done": self.last_done,
            "held_frames": self.held_frames,
        }

    def load_state_dict(self, state: dict) -> None:
        self.held = state["held"].clone()
        self.last_done = bool(state["last_done"])
        self.held_frames = int(state["held_frames"])


class DriftSignal:
    """The background error outside the blob, relative to a reference level.

    ``reference``: the level the autoencoders were made for, one number per camera;
    None: the mean over the first ``window`` frames ``update`` sees (a run's first
    frames, in the scene the autoencoders were pretrained on), unless ``update`` is
    given ``expected``, the error each frame should have in the pretrained scene
    (the empty scene's error map at its pose): then the reference is that map's
    mean over the same kept pixels, averaged like the level, so that a policy
    looking elsewhere does not read as drift. ``update`` folds a batch's mean
    error over kept pixels into an exponential average; ``ratio`` is that average
    over the reference (1: no drift; None while calibrating)."""

    def __init__(
        self,
        reference: Sequence[float] | None = None,
        smoothing: float = 0.05,
        window: int = 1,
    ):
        if not 0 < smoothing <= 1 or window < 1:
            raise ValueError(
                f"DriftSignal needs smoothing in (0, 1] and window >= 1, got "
                f"{smoothing} and {window}"
            )
        self.smoothing, self.window = smoothing, window
        self.reference = self.level = None
        self._sum = self._count = None  # the calibration's kept error and pixels
        self._frames = 0
        if reference is not None:
            self._set_reference(torch.tensor([float(r) for r in reference]))

    def _set_reference(self, reference: torch.Tensor) -> None:
        if reference.min() <= 0:
            raise ValueError(f"DriftSignal needs positive references, got {reference}")
        self.reference, self.level = reference, reference.clone()

    def update(
        self,
        errors: torch.Tensor,
        keep: torch.Tensor,
        expected: torch.Tensor | None = None,
    ) -> torch.Tensor | None:
        """(cameras, N, S, S) error maps and keep masks (and ``expected`` maps) ->
        the new ratio per camera."""
        kept = keep.to(errors.dtype)
        error_sum, pixels = (errors * kept).sum((-1, -2, -3)), kept.sum((-1, -2, -3))
        batch = error_sum / pixels.clamp(1.0)
        if expected is not None:  # the pretrained scene's error at these poses
            floor = (expected * kept).sum((-1, -2, -3)) / pixels.clamp(1.0)
            floor = floor.clamp(min=1e-6)
            if self.reference is None:
                self.reference, self.level = floor, batch
                return self.ratio
            self.reference = self._follow(self.reference, floor)
        elif self.reference is None:
            self._sum = error_sum if self._sum is None else self._sum + error_sum
            self._count = pixels if self._count is None else self._count + pixels
            self._frames += errors.shape[1]
            if self._frames >= self.window:
                self._set_reference(self._sum / self._count.clamp(1.0))
            return None
        self.level = self._follow(self.level, batch)
        return self.ratio

    def _follow(self, average: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
        """One step of the exponential average towards ``value``."""
        return (1 - self.smoothing) * average + self.smoothing * value

    @property
    def ratio(self) -> torch.Tensor | None:
        return None if self.reference is None else self.level / self.reference

    def state_dict(self) -> dict:
        return {
            "reference": self.reference,
            "level": self.level,
            "sum": self._sum,
            "count": self._count,
            "frames": self._frames,
        }

    def load_state_dict(self, state: dict) -> None:
        self.reference, self.level = state["reference"], state["level"]
        self._sum, self._count = state["sum"], state["count"]
        self._frames = int(state["frames"])


class OnlineAdapter:
    """Online updates of per-camera autoencoders from the learner's own frames.

    ``observe`` stores frames (uint8 or [0, 1] floats, (N, C, S, S) per camera) with
    their keep masks in a ring buffer of ``memory`` frames; every ``every`` observed
    frames ``step`` draws ``batch`` of them per camera and takes ``updates`` Adam
    steps of ``lr`` on the masked loss. The cost per frame is about
    ``updates * batch / every`` autoencoder passes forward and backward.

    ``overlap``: the steps of a round run on a second thread, on ``trained`` (a copy
    of ``autoencoders``), while the caller goes on; the next round first waits for
    them and copies ``trained`` into ``autoencoders`` in place. The detector's
    models so lag the trained ones by one round. The draws are made by the caller and
    the thread takes the caller's intra-op thread count, so a round's numbers are the
    in-line round's (tested), as long as the caller does not change torch's global
    settings while a round runs (a detector's ``leave_global_flags``). Without it the
    steps run in the call and ``trained`` is ``autoencoders``."""

    def __init__(
        self,
        autoencoders: Sequence[nn.Module],
        *,
        lr: float = 1e-4,
        every: int = 500,
        batch: int = 32,
        updates: int = 1,
        memory: int = 2000,
        seed: int = 0,
        overlap: bool = False,
    ):
        for name, value in (("every", every), ("batch", batch), ("memory", memory)):
            if value < 1:
                raise ValueError(f"OnlineAdapter {name} must be >= 1, got {value}")
        if updates < 0 or not lr > 0:
            raise ValueError(
                f"OnlineAdapter needs updates >= 0 and lr > 0, got {updates}, {lr}"
            )
        self.autoencoders = list(autoencoders)
        self.overlap = overlap
        self.trained = (
            [copy.deepcopy(ae) for ae in self.autoencoders]
            if overlap
            else self.autoencoders
        )
        self.every, self.batch, self.updates = every, batch, updates
        self.memory = memory
        params = [p for ae in self.trained for p in ae.parameters()]
        for param in params:  # a detector's autoencoders are frozen until now
            param.requires_grad_(True)
        # fused: one kernel per parameter for the whole Adam step; the loop of small
        # ops of the default (single-tensor on CPU) was 37 % of a round
        self.optimizer = torch.optim.Adam(params, lr=lr, fused=True)
        self.generator = torch.Generator().manual_seed(seed)
        self.frames: list[torch.Tensor | None] = [None] * len(self.autoencoders)
        self.keeps: list[torch.Tensor | None] = [None] * len(self.autoencoders)
        self.count = 0  # frames observed (per camera)
        self.since = 0  # frames observed since the last update
        self._thread: threading.Thread | None = None
        self._outcome: dict = {}  # the running round's loss or error
        self.pending = False  # trained holds a round the detector has not taken

    def observe(self, images: Sequence[torch.Tensor], keeps: Sequence[torch.Tensor]):
        """Store one batch of frames per camera (the newest replace the oldest)."""
        n = images[0].shape[0]
        for c, (image, keep) in enumerate(zip(images, keeps, strict=True)):
            image = _as_uint8(image)
            if self.frames[c] is None:
                shape = (self.memory, *image.shape[1:])
                self.frames[c] = torch.zeros(shape, dtype=torch.uint8)
                self.keeps[c] = torch.zeros(self.memory, *keep.shape[1:], dtype=bool)
            slots = (self.count + torch.arange(n)) % self.memory
            self.frames[c][slots] = image
            self.keeps[c][slots] = keep
        self.count += n
        self.since += n

    @property
    def due(self) -> bool:
        return self.since >= self.every and self.count > 0

    def step(self) -> float | None:
        """The round, when due: the mean masked loss before its steps (None: not
        due). With ``overlap``: the previous round's, whose result the detector's
        autoencoders take now (None for the first round)."""
        if not self.due:
            return None
        self.since = 0
        stored = min(self.count, self.memory)
        draws = []  # drawn here, in the caller's order: the same on any thread
        for _ in range(self.updates):
            index = torch.randint(stored, (self.batch,), generator=self.generator)
            draws.append(
                [
                    (f[index], k[index])
                    for f, k in zip(self.frames, self.keeps, strict=True)
                ]
            )
        if not self.overlap:
            return self._round(draws)
        loss = self.take()
        self._outcome = {}
        self._thread = threading.Thread(  # with the caller's intra-op threads
            target=self._run,
            args=(draws, torch.get_num_threads()),
            name="fixrl-adapter",
        )
        self._thread.start()
        return loss

    def take(self) -> float | None:
        """Wait for the running round (``overlap``) and copy its result into the
        detector's autoencoders; its loss (None: no round was pending)."""
        loss = self.wait()
        if not self.pending:
            return None
        for ae, trained in zip(self.autoencoders, self.trained, strict=True):
            ae.load_state_dict(trained.state_dict())  # in place: the stack sees it
        self.pending = False
        return loss

    def wait(self) -> float | None:
        """Wait for the running round, if any, and return its loss."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None
            if "error" in self._outcome:
                raise RuntimeError("the adapter's update round failed") from (
                    self._outcome.pop("error")
                )
            self.pending = True
        return self._outcome.get("loss")

    def _run(self, draws: list, threads: int) -> None:
        try:
            # a new thread starts with torch's default thread count, not the one
            # the caller set, and another count rounds the same sums differently
            torch.set_num_threads(threads)
            self._outcome["loss"] = self._round(draws)
        except BaseException as error:  # re-raised by wait(), in the caller
            self._outcome["error"] = error

    def _round(self, draws: list) -> float | None:
        """The Adam steps on ``draws``: per step, per camera, (frames, keeps)."""
        losses = []
        for ae in self.trained:
            ae.train()
        for batches in draws:
            loss = torch.zeros(())
            for ae, (frames, keep) in zip(self.trained, batches, strict=True):
                x = frames.float() / 255.0
                loss = loss + masked_reconstruction_loss(x, ae(x), keep)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            losses.append(float(loss.detach()) / len(self.trained))
        for ae in self.trained:
            ae.eval()
        return sum(losses) / len(losses) if losses else None

    def state_dict(self) -> dict:
        """Everything a resumed run needs to continue the adaptation exactly (a
        running round is waited for, not taken: the detector takes it when it
        would have)."""
        self.wait()
        state = {
            "autoencoders": [ae.state_dict() for ae in self.autoencoders],
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "frames": self.frames,
            "keeps": self.keeps,
            "count": self.count,
            "since": self.since,
        }
        if self.overlap:
            state["trained"] = [ae.state_dict() for ae in self.trained]
            state["pending"] = self.pending
            state["pending_loss"] = self._outcome.get("loss")
        return state

    def load_state_dict(self, state: dict) -> None:
        self.wait()
        for ae, weights in zip(self.autoencoders, state["autoencoders"], strict=True):
            ae.load_state_dict(weights)
        if self.overlap:  # a state saved without overlap: trained = the detector's
            trained = state.get("trained", state["autoencoders"])
            for ae, weights in zip(self.trained, trained, strict=True):
                ae.load_state_dict(weights)
            self.pending = bool(state.get("pending", False))
            self._outcome = {"loss": state.get("pending_loss")}
        self.optimizer.load_state_dict(state["optimizer"])
        match_layout(self.optimizer)  # a checkpoint saved before the stack's layout
        self.generator.set_state(state["generator"])
        self.frames = [None if f is None else f.clone() for f in state["frames"]]
        self.keeps = [None if k is None else k.clone() for k in state["keeps"]]
        self.count, self.since = int(state["count"]), int(state["since"])


class FloorFollower:
    """Keeps a ``BackgroundErrors`` floor in step with adapting autoencoders.

    ``observe(camera, pan, tilt, errors, keep)``: (N,) joints, (N, S, S) error maps
    of the current autoencoders and keep masks. Each frame moves the floor view of
    the grid pose nearest its (pan, tilt) towards its error at the kept pixels, by
    ``rate`` (0: the floor stays the pretrained one). The views a run has touched
    are kept as floats, so that small steps are not rounded away in the floor's
    uint8 maps; they are the state a checkpoint holds (a few per visited pose, not
    the whole grid)."""

    def __init__(self, background: BackgroundErrors, rate: float = 0.05):
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"FloorFollower rate must be in [0, 1], got {rate}")
        self.background, self.rate = background, rate
        self.views: dict[tuple[int, int, int], torch.Tensor] = {}

    def _maps(self, camera: int) -> torch.Tensor:
        return getattr(self.background, f"maps_{camera}")

    def observe(
        self,
        camera: int,
        pan: torch.Tensor,
        tilt: torch.Tensor,
        errors: torch.Tensor,
        keep: torch.Tensor,
    ) -> None:
        if self.rate == 0.0:
            return
        i, j = (x.tolist() for x in self.background.nearest_pose(camera, pan, tilt))
        poses = list(zip([camera] * len(i), i, j, strict=True))
        target = errors.clamp(max=1.0)
        if len(set(poses)) < len(poses):  # a pose twice: one frame after the other
            for n, key in enumerate(poses):
                self._fold([key], target[n : n + 1], keep[n : n + 1])
        else:  # the frames' poses differ (the usual case): all at once
            self._fold(poses, target, keep)

    def _fold(self, poses: list, target: torch.Tensor, keep: torch.Tensor) -> None:
        """Move the views of distinct ``poses`` towards (N, S, S) ``target``."""
        maps = self._maps(poses[0][0])
        views = [self.views.get(key) for key in poses]
        views = torch.stack(
            [
                maps[key[1], key[2]].float() / 255.0 if view is None else view
                for key, view in zip(poses, views, strict=True)
            ]
        )
        views = torch.where(keep, views + self.rate * (target - views), views)
        stored = _as_uint8(views)
        for n, key in enumerate(poses):
            self.views[key] = views[n]
            maps[key[1], key[2]] = stored[n]

    def state_dict(self) -> dict:
        keys = sorted(self.views)
        return {
            "poses": torch.tensor(keys, dtype=torch.long).reshape(-1, 3),
            "views": torch.stack([self.views[k] for k in keys]) if keys else None,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore the touched views onto the pretrained floor they started from."""
        self.views = {}
        if state["views"] is None:
            return
        for key, view in zip(state["poses"].tolist(), state["views"], strict=True):
            camera, i, j = key
            self.views[(camera, i, j)] = view.clone()
            self._maps(camera)[i, j] = _as_uint8(view)


def _as_uint8(image: torch.Tensor) -> torch.Tensor:
    if image.dtype == torch.uint8:
        return image
    return (image.clamp(0, 1) * 255.0).round().to(torch.uint8)
