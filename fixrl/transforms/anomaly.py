"""``AnomalyDetection``: the object from the autoencoder's error (Fig. 4, eqs. 5-6).

Per camera: I_hat = A_psi(I_gray); error map |I - I_hat| (for colour images, beyond
the paper, the Euclidean norm of the per-channel errors); the N = 150 pixels of
largest error P_j with weights I(j) = their error values; the kernel density

    p(i) = 1/N sum_j I(j) K(P_i - P_j),  K(D) = exp(-0.5 ||D||^2 / h^2) / (2 pi)  (5)

and the detection P_O = P_k, k = argmax_i p(i) (eq. 6). Weighting by the error (not by
the image brightness) matters: bright floor and table areas would outweigh dark
objects. Positions are in pixels of the gray map with h = 1 map pixel (the paper's
unit variance; 4 px of the 200 x 200 frame). Eq. 5 prints the unsquared norm
exp(-0.5 ||D||); ``squared_norm=False`` reproduces that literal reading (a Laplace-like
kernel), the default ``True`` is the Gaussian the text names.

Beyond eq. 6 (a parameter; ``refine_steps=0`` is the paper's bare argmax): the
transform refines P_k by a few mean-shift steps over the same weighted points, a
sub-pixel position instead of the argmax cell's centre; ``center="blob"`` replaces it
by the error-weighted centroid of the connected blob around P_k (``fixrl.transforms.
centre``), the projection of the object's centre also where its surface is not (a
torus); ``center="silhouette"`` by the centroid of the object's silhouette, which the
object's colour contrast does not pull. Both cameras' autoencoders run in one batched
call (``StackedAutoencoders``) when they share a config. See docs/reward.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, get_args

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Composite, Unbounded

from fixrl import keys
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.models.stacked import StackedAutoencoders
from fixrl.transforms._observation import ObservationTransform
from fixrl.transforms.background import BackgroundErrors
from fixrl.transforms.centre import (
    BLOB_THRESHOLD,
    blob_centroid,
    peak_error,
    silhouette_centroid,
)
from fixrl.transforms.kde import N_TOP, kde_detect

__all__ = ["AnomalyDetection", "channel_error", "kde_detect"]

REFINE_STEPS = 3  # mean-shift steps after the argmax (0: eq. 6 literally)
REFINE_BANDWIDTH = 3.0  # their kernel sd, gray-map pixels
STACKED_MAX_BATCH = 16  # per-camera batch up to which the stacked forward is used
# P_O: refined KDE argmax (eq. 6), the blob's centroid, or its silhouette's
DetectorCenter = Literal["kde", "blob", "silhouette"]
CENTERS: tuple[str, ...] = get_args(DetectorCenter)
CENTROIDS = {"blob": blob_centroid, "silhouette": silhouette_centroid}


class AnomalyDetection(ObservationTransform):
    """Writes each camera's detected object position P_O^c in the full-frame pixels.

    Args:
        autoencoders: (left, right) pretrained ``TiedAutoencoder`` s (registered
            submodules: they appear in ``state_dict``); used in eval mode, no grad.

    Keyword Args:
        in_keys: images (..., C, S, S) with C the autoencoders' ``channels``; default
            ``(GRAY_LEFT, GRAY_RIGHT)`` for gray (C = 1) autoencoders and
            ``(COLOR_LEFT, COLOR_RIGHT)`` for colour (C = 3) ones.
        out_keys: detections (..., 2) as (u, v), default
            ``(DETECTION_LEFT, DETECTION_RIGHT)``.
        n_top: N, the number of largest-error pixels (150).
        bandwidth: kernel standard deviation in gray-map pixels (1.0, unit variance).
        squared_norm: Gaussian ``exp(-0.5 d^2)`` (True) or eq. 5 literally
            ``exp(-0.5 d)`` (False).
        frame_size: side of the frame the detections are written in (200).
        error_map_keys: if given, also write the error maps |I - I_hat| (..., S, S)
            there (e.g. ``(ERROR_MAP_LEFT, ERROR_MAP_RIGHT)``), for figures.
        raw_error_map_keys: if given, also write there the error maps before the
            background floor is subtracted (the autoencoders' own error: what the
            adaptive background model reads, so that it needs no second pass).
        refine_steps: mean-shift steps from the argmax P_k (``kde_detect``), a
            sub-pixel refinement beyond eq. 6; 0 is the paper's bare argmax.
        refine_bandwidth: sd of the refinement's Gaussian, gray-map pixels.
        center: ``"kde"`` (the refined argmax of eqs. 5-6), ``"blob"`` (the
            error-weighted centroid of the connected region around it,
            ``blob_centroid``) or ``"silhouette"`` (that region grown to the
            background's level, saturating weights: ``silhouette_centroid``).
        blob_threshold: the blob's threshold as a share of its peak error.
        peak_keys: if given, also write there each camera's peak error (the largest
            error within one map pixel of the KDE argmax), a confidence signal.
        background: ``BackgroundErrors`` of the autoencoders (beyond the paper):
            detect on max(E - floor, 0), the floor being the empty scene's own error
            at the camera's pose (``fixrl.transforms.background``); None: on E.
        joints_key: the joints q = (left pan, right pan, tilt) that index the floor;
            camera c reads its pan q[c] and the tilt q[2].
        stacked: run all cameras' autoencoders in one batched call
            (``StackedAutoencoders``) when they share a config and every camera's
            image is there, for batches of at most ``STACKED_MAX_BATCH`` per
            camera; same outputs as the per-camera calls up to float rounding.
    """

    def __init__(
        self,
        autoencoders: Sequence[nn.Module],
        *,
        in_keys: Sequence | None = None,
        out_keys: Sequence = (keys.DETECTION_LEFT, keys.DETECTION_RIGHT),
        n_top: int = N_TOP,
        bandwidth: float = 1.0,
        squared_norm: bool = True,
        frame_size: int = FULL_IMAGE_SIZE,
        error_map_keys: Sequence | None = None,
        raw_error_map_keys: Sequence | None = None,
        refine_steps: int = REFINE_STEPS,
        refine_bandwidth: float = REFINE_BANDWIDTH,
        center: str = "kde",
        blob_threshold: float = BLOB_THRESHOLD,
        peak_keys: Sequence | None = None,
        background: BackgroundErrors | None = None,
        joints_key=keys.JOINTS,
        stacked: bool = True,
    ):
        found = {
            getattr(getattr(a, "config", None), "channels", 1) for a in autoencoders
        }
        channels = found.pop() if len(found) == 1 else None
        if in_keys is None:
            colour = channels == 3
            in_keys = (
                (keys.COLOR_LEFT, keys.COLOR_RIGHT)
                if colour
                else (keys.GRAY_LEFT, keys.GRAY_RIGHT)
            )
        if center not in CENTERS:
            raise ValueError(f"center must be one of {CENTERS}, got {center!r}")
        if not 0.0 < blob_threshold <= 1.0:
            raise ValueError(f"blob_threshold must be in (0, 1], got {blob_threshold}")
        if not len(autoencoders) == len(in_keys) == len(out_keys):
            raise ValueError(
                f"need one autoencoder per in_key/out_key, got "
                f"{len(autoencoders)}, {in_keys}, {out_keys}"
            )
        for name, given in (
            ("error_map_keys", error_map_keys),
            ("raw_error_map_keys", raw_error_map_keys),
        ):
            if given is not None and len(given) != len(in_keys):
                raise ValueError(f"{name} {given} must match in_keys {in_keys}")
        if n_top < 1 or bandwidth <= 0 or refine_steps < 0 or refine_bandwidth <= 0:
            raise ValueError(
                f"need n_top >= 1, bandwidth > 0, refine_steps >= 0 and "
                f"refine_bandwidth > 0, got {n_top}, {bandwidth}, {refine_steps}, "
                f"{refine_bandwidth}"
            )
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.channels = channels
        self.autoencoders = nn.ModuleList(autoencoders).eval().requires_grad_(False)
        self.n_top, self.bandwidth, self.squared_norm = n_top, bandwidth, squared_norm
        self.frame_size = frame_size
        self.error_map_keys = list(error_map_keys) if error_map_keys else None
        self.raw_error_map_keys = (
            list(raw_error_map_keys) if raw_error_map_keys else None
        )
        self.refine_steps, self.refine_bandwidth = refine_steps, refine_bandwidth
        self.center, self.blob_threshold = center, blob_threshold
        self.peak_keys = list(peak_keys) if peak_keys else None
        self.background, self.joints_key = background, joints_key
        configs = {getattr(ae, "config", None) for ae in self.autoencoders}
        same = len(configs) == 1 and None not in configs
        self._stacked = (
            StackedAutoencoders(list(self.autoencoders)) if stacked and same else None
        )

    def leave_global_flags(self) -> None:
        """Never switch torch's global oneDNN flag (``StackedAutoencoders``), for a
        process whose other threads run convolutions while this detector runs."""
        if self._stacked is not None:
            self._stacked.switch_onednn = False

    def train(self, mode: bool = True) -> AnomalyDetection:
        # the autoencoders are frozen background models: keep them in eval mode
        super().train(mode)
        self.autoencoders.eval()
        return self

    @torch.no_grad()
    def error_map(self, image: torch.Tensor, camera: int) -> torch.Tensor:
        """(..., C, S, S) images -> (..., S, S) error map |I - A_psi(I)| (Fig. 4): the
        Euclidean norm over the C channels (the absolute error for gray)."""
        return channel_error(image, self.autoencoders[camera](image))

    @torch.no_grad()
    def locate(self, error: torch.Tensor) -> torch.Tensor:
        """(..., S, S) error maps -> (..., 2) full-frame detections (eqs. 5-6, and the
        blob centroid for ``center="blob"``)."""
        return self._locate(error)[0]

    def _locate(self, error: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        position = kde_detect(
            error,
            n_top=self.n_top,
            bandwidth=self.bandwidth,
            squared_norm=self.squared_norm,
            refine_steps=self.refine_steps,
            refine_bandwidth=self.refine_bandwidth,
        )
        peak = peak_error(error, position) if self.peak_keys else None
        if self.center in CENTROIDS:
            position = CENTROIDS[self.center](
                error, position, rel_threshold=self.blob_threshold
            )
        return position * (self.frame_size / error.shape[-1]), peak

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        images = {}
        for c, in_key in enumerate(self.in_keys):
            gray = next_tensordict.get(in_key, None)
            if gray is None:
                if self.missing_tolerance:
                    continue
                raise KeyError(
                    f"{in_key!r} not found: put DownsampleGray (or DownsampleColor "
                    "for colour autoencoders) before AnomalyDetection"
                )
            self._check_channels(in_key, gray)
            images[c] = gray
        if not images:
            return next_tensordict
        raw = self.error_maps(list(images.values()), cameras=list(images), floor=False)
        error = (
            raw
            if self.background is None
            else self._above_floor(
                next_tensordict.get(self.joints_key, None), raw, list(images)
            )
        )
        # one KDE call for all cameras (half the per-call overhead at batch 1)
        positions, peaks = self._locate(error)
        for i, c in enumerate(images):
            next_tensordict.set(self.out_keys[c], positions[i])
            if self.error_map_keys:
                next_tensordict.set(self.error_map_keys[c], error[i])
            if self.raw_error_map_keys:
                next_tensordict.set(self.raw_error_map_keys[c], raw[i])
            if self.peak_keys:
                next_tensordict.set(self.peak_keys[c], peaks[i])
        return next_tensordict

    @torch.no_grad()
    def error_maps(
        self,
        images: list[torch.Tensor],
        joints: torch.Tensor | None = None,
        *,
        cameras: list[int] | None = None,
        floor: bool = True,
    ) -> torch.Tensor:
        """Camera c's (..., K, S, S) image -> its (..., S, S) error map, stacked
        (C, ..., S, S): |I - A_psi(I)| over the K channels (Fig. 4), in one batched
        call of all autoencoders when it applies, then above the background floor
        at the joints q (..., 3) when the detector has one (and ``floor``).
        ``cameras``: the camera of each image (default: 0, 1, ...)."""
        cameras = list(range(len(images))) if cameras is None else cameras
        if (
            self._stacked is not None
            and len(images) == len(self.autoencoders)
            and images[0][..., 0, 0, 0].numel() <= STACKED_MAX_BATCH
            and all(g.shape == images[0].shape for g in images)
        ):
            stack = torch.stack(images)
            error = channel_error(stack, self._stacked(stack))
        else:
            error = torch.stack(
                [self.error_map(g, c) for c, g in zip(cameras, images, strict=True)]
            )
        if self.background is not None and floor:
            error = self._above_floor(joints, error, cameras)
        return error

    def _above_floor(self, q, error: torch.Tensor, cameras: list[int]):
        """max(E - floor, 0) per camera, the floor at the camera's (pan, tilt)."""
        if q is None:
            raise KeyError(
                f"{self.joints_key!r} not found: the background floor needs the joints"
            )
        if cameras == list(range(self.background.n_cameras)):
            floors = self.background.floors(q)  # every camera in one lookup
        else:
            floors = torch.stack(
                [self.background.floor(c, q[..., c], q[..., 2]) for c in cameras]
            )
        return (error - floors).clamp_(min=0.0)

    def _check_channels(self, key, image: torch.Tensor) -> None:
        if self.channels is not None and image.shape[-3] != self.channels:
            kind = {1: "gray", 3: "rgb"}.get(self.channels, f"{self.channels}-channel")
            raise ValueError(
                f"the autoencoders read {self.channels}-channel ({kind}) images, got "
                f"{tuple(image.shape)} under {key!r}: give the detector "
                f"{'DownsampleColor' if self.channels == 3 else 'DownsampleGray'} "
                f"images, or autoencoders of this input (`python -m fixrl.pretrain "
                f"--detector-input {'gray' if image.shape[-3] == 1 else 'rgb'}`)"
            )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for c, (in_key, out_key) in enumerate(
            zip(self.in_keys, self.out_keys, strict=True)
        ):
            spec = observation_spec[in_key]
            lead = spec.shape[:-3]
            observation_spec[out_key] = Unbounded(
                (*lead, 2), dtype=torch.float32, device=spec.device
            )
            for map_keys in (self.error_map_keys, self.raw_error_map_keys):
                if map_keys:
                    observation_spec[map_keys[c]] = Unbounded(
                        (*lead, *spec.shape[-2:]),
                        dtype=torch.float32,
                        device=spec.device,
                    )
            if self.peak_keys:
                observation_spec[self.peak_keys[c]] = Unbounded(
                    lead, dtype=torch.float32, device=spec.device
                )
        return observation_spec


def channel_error(image: torch.Tensor, reconstruction: torch.Tensor) -> torch.Tensor:
    """(..., C, S, S) pair -> (..., S, S): sqrt(sum_c (I_c - I_hat_c)^2), the absolute
    error |I - I_hat| of Fig. 4 for one channel, the colour distance for three."""
    diff = image - reconstruction
    if diff.shape[-3] == 1:
        return diff.abs_().squeeze(-3)
    # not linalg.vector_norm(dim=-3): its strided reduction was ~30x slower on
    # (2, 3, 50, 50) maps
    return diff.square_().sum(-3).sqrt_()
