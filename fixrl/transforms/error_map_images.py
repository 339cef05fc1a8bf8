"""``ErrorMapImages``: pi's images from the detector's error map (beyond the paper).

``--policy-input anomaly``: per camera, pi and Q read the autoencoder's error map
above the background floor, max(|I - A_psi(I)| - floor, 0) (Fig. 4; the map eqs. 5-6
read), clipped to [0, 1]: what is not the empty table, whatever its colour, shading
or size. ``gray_anomaly``: the gray image, then that map (two channels per camera).

The map is the weak reward's own evidence: the detection P_O, and so eqs. 7-8, are a
function of it, and it needs no label, no model and no calibration. It is written by
``AnomalyDetection(error_map_keys=...)``, which must come first in the ``Compose``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite

from fixrl import keys
from fixrl.transforms._observation import ObservationTransform


class ErrorMapImages(ObservationTransform):
    """Per camera, the error map (..., S, S) -> float32 (..., C, S, S) in [0, 1].

    Keyword Args:
        with_gray: put the gray image (..., 1, S, S) first (C = 2); False: the map
            alone (C = 1).
        map_keys: the error maps, default ``(ERROR_MAP_LEFT, ERROR_MAP_RIGHT)``.
        gray_keys: the gray images, default ``(GRAY_LEFT, GRAY_RIGHT)``.
        out_keys: pi's images, default ``(POLICY_ANOMALY_LEFT, POLICY_ANOMALY_RIGHT)``.
    """

    def __init__(
        self,
        *,
        with_gray: bool = False,
        map_keys: Sequence = (keys.ERROR_MAP_LEFT, keys.ERROR_MAP_RIGHT),
        gray_keys: Sequence = (keys.GRAY_LEFT, keys.GRAY_RIGHT),
        out_keys: Sequence = (keys.POLICY_ANOMALY_LEFT, keys.POLICY_ANOMALY_RIGHT),
    ):
        if not len(map_keys) == len(gray_keys) == len(out_keys):
            raise ValueError(
                f"map_keys {map_keys}, gray_keys {gray_keys} and out_keys {out_keys} "
                "differ in length"
            )
        in_keys = [*map_keys, *gray_keys] if with_gray else list(map_keys)
        super().__init__(in_keys=in_keys, out_keys=list(out_keys))
        self.with_gray = with_gray
        self.map_keys, self.gray_keys = list(map_keys), list(gray_keys)
        self.channels = 2 if with_gray else 1

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for c, out_key in enumerate(self.out_keys):
            error = next_tensordict.get(self.map_keys[c], None)
            if error is None:
                if self.missing_tolerance:
                    continue
                raise KeyError(
                    f"{self.map_keys[c]!r} not found: put AnomalyDetection with "
                    "error_map_keys before ErrorMapImages"
                )
            image = error.clamp(0.0, 1.0).unsqueeze(-3)
            if self.with_gray:
                gray = next_tensordict.get(self.gray_keys[c])
                if gray.shape[-2:] != image.shape[-2:]:
                    raise ValueError(
                        f"the gray image {tuple(gray.shape)} and the error map "
                        f"{tuple(error.shape)} differ in size: give pi gray images of "
                        "the detector's size (--policy-image-size)"
                    )
                image = torch.cat([gray, image], dim=-3)
            next_tensordict.set(out_key, image)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for map_key, out_key in zip(self.map_keys, self.out_keys, strict=True):
            spec = observation_spec[map_key]
            shape = (*spec.shape[:-2], self.channels, *spec.shape[-2:])
            observation_spec[out_key] = Bounded(
                0.0, 1.0, shape, dtype=torch.float32, device=spec.device
            )
        return observation_spec
