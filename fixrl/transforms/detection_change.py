"""``DetectionChange``: Delta Det and ||Delta q||_2 of each transition (SII-C3).

Algorithm 1, line 11 computes |Delta Det_t| beside r_t: the Euclidean distance, in the
pixels of the 200 x 200 frame, between the detections of s_t and s_{t+1}, per camera.
The GP outlier filter (``fixrl.transforms.gp_filter``) models it as a function of the
amplitude of the executed move ||Delta q||_2 = ||q_{t+1} - q_t||_2 (the executed move,
not the commanded action: the joint limits clamp the action).

Beyond the paper, ``two_step=True`` also writes both quantities over two steps,
t-1 -> t+1, for the filter's two-step test (``GPOutlierFilter(two_step=True)``): an
isolated impulse at t makes both transitions around it jump, but only the first one's
reward read it; the detections at t-1 and t+1 agree with the move between them.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from fixrl import keys

# the joints that move each camera: q = (J1, J2, J3) = (left pan, right pan, tilt)
CAMERA_JOINTS = ((0, 2), (1, 2))


class DetectionChange(Transform):
    """Write Delta Det (per camera) and ||Delta q||_2 into the ``"next"`` data.

    ``next[detection_change_key]`` has shape ``(*batch, n_cameras)`` (px) and
    ``next[joint_step_key]`` shape ``(*batch, 1)`` (rad). At reset both are 0 (no
    transition yet).

    A NaN detection (none available at t or t+1) gives a NaN Delta Det for that camera;
    the GP filter never trains on NaN and rejects such a transition once fitted (its
    reward is not trustworthy either).

    Used in an env (``TransformedEnv``) the detections at t are read from the root of
    the step's tensordict, so the transform that writes them (``AnomalyDetection`` or
    the truth keys) must come earlier in the ``Compose``. On a transition sampled from
    a replay buffer, :meth:`forward` reads the root (t) and ``"next"`` (t+1) entries.

    Keyword Args:
        detection_keys: the per-camera detection keys (u, v), 200 x 200 frame.
        joints_key: the joint configuration q.
        camera_joints: beyond the paper: per camera, the indices of the joints that
            move it (``CAMERA_JOINTS`` = left pan + tilt, right pan + tilt); the step
            norm is then per camera, shape ``(*batch, n_cameras)``. ``None`` (the
            paper): ||Delta q||_2 over all joints, shape ``(*batch, 1)``.
        detection_change_key: output, Delta Det per camera.
        joint_step_key: output, ||Delta q||_2.
        two_step: beyond the paper: also write ``two_step_change_key`` and
            ``two_step_norm_key``, Delta Det and ||Delta q||_2 of t-1 -> t+1 (NaN on
            the first step of an episode), carrying the detections and joints of t
            one step under ``detection_before_key`` / ``joints_before_key``.
    """

    def __init__(
        self,
        *,
        detection_keys: Sequence[NestedKey] = (
            keys.DETECTION_LEFT,
            keys.DETECTION_RIGHT,
        ),
        joints_key: NestedKey = keys.JOINTS,
        camera_joints: Sequence[Sequence[int]] | None = None,
        detection_change_key: NestedKey = keys.DETECTION_CHANGE_PX,
        joint_step_key: NestedKey = keys.JOINT_STEP_NORM,
        two_step: bool = False,
        detection_before_key: NestedKey = keys.DETECTION_BEFORE,
        joints_before_key: NestedKey = keys.JOINTS_BEFORE,
        two_step_change_key: NestedKey = keys.DETECTION_CHANGE_2_PX,
        two_step_norm_key: NestedKey = keys.JOINT_STEP_NORM_2,
    ):
        detection_keys = list(detection_keys)
        if not detection_keys:
            raise ValueError("detection_keys must name at least one camera, got []")
        if camera_joints is not None and len(camera_joints) != len(detection_keys):
            raise ValueError(
                f"camera_joints needs one joint list per camera "
                f"({len(detection_keys)}), got {camera_joints}"
            )
        carried = [detection_before_key, joints_before_key] if two_step else []
        two = [two_step_change_key, two_step_norm_key] if two_step else []
        super().__init__(
            in_keys=[*detection_keys, joints_key, *carried],
            out_keys=[detection_change_key, joint_step_key, *carried, *two],
        )
        self.detection_keys = detection_keys
        self.joints_key = joints_key
        self.camera_joints = (
            None if camera_joints is None else [list(j) for j in camera_joints]
        )
        self.detection_change_key = detection_change_key
        self.joint_step_key = joint_step_key
        self.two_step = two_step
        self.detection_before_key = detection_before_key
        self.joints_before_key = joints_before_key
        self.two_step_change_key = two_step_change_key
        self.two_step_norm_key = two_step_norm_key

    def _step_norm(self, step: torch.Tensor) -> torch.Tensor:
        """||Delta q||_2 over all joints (the paper), or per camera's joints."""
        if self.camera_joints is None:
            return torch.linalg.vector_norm(step, dim=-1, keepdim=True)
        return torch.stack(
            [
                torch.linalg.vector_norm(step[..., j], dim=-1)
                for j in self.camera_joints
            ],
            dim=-1,
        )

    def _detections(self, td: TensorDictBase) -> torch.Tensor:
        """(*batch, n_cameras, 2): the per-camera detections, stacked."""
        return torch.stack([td.get(k) for k in self.detection_keys], dim=-2)

    def _compute(self, before: TensorDictBase, after: TensorDictBase) -> None:
        """Write both quantities of the transition before -> after into ``after``."""
        det_t, det_t1 = self._detections(before), self._detections(after)
        q_t, q_t1 = before.get(self.joints_key), after.get(self.joints_key)
        change = torch.linalg.vector_norm(det_t1 - det_t, dim=-1)
        after.set(self.detection_change_key, change.to(torch.float32))
        after.set(self.joint_step_key, self._step_norm(q_t1 - q_t).to(torch.float32))
        if self.two_step:  # t-1 -> t+1, from what the step before carried
            det_prev = before.get(self.detection_before_key)
            q_prev = before.get(self.joints_before_key)
            change_2 = torch.linalg.vector_norm(det_t1 - det_prev, dim=-1)
            after.set(self.two_step_change_key, change_2.to(torch.float32))
            after.set(
                self.two_step_norm_key, self._step_norm(q_t1 - q_prev).to(torch.float32)
            )
            after.set(self.detection_before_key, det_t.to(torch.float32))
            after.set(self.joints_before_key, q_t.to(torch.float32))

    @property
    def _step_dim(self) -> int:
        return 1 if self.camera_joints is None else len(self.camera_joints)

    def _step(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        self._compute(tensordict, next_tensordict)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        shape, dev = tensordict_reset.shape, tensordict_reset.device
        n_cam = len(self.detection_keys)
        tensordict_reset.set(
            self.detection_change_key, torch.zeros(*shape, n_cam, device=dev)
        )
        tensordict_reset.set(
            self.joint_step_key, torch.zeros(*shape, self._step_dim, device=dev)
        )
        if self.two_step:  # no t-1 yet: the first step's two-step values are NaN
            nan = dict(fill_value=float("nan"), device=dev)
            n_joints = tensordict_reset.get(self.joints_key).shape[-1]
            for key, tail in (
                (self.detection_before_key, (n_cam, 2)),
                (self.joints_before_key, (n_joints,)),
                (self.two_step_change_key, (n_cam,)),
                (self.two_step_norm_key, (self._step_dim,)),
            ):
                tensordict_reset.set(key, torch.full((*shape, *tail), **nan))
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """On a transition (root = t, ``"next"`` = t+1), e.g. from a replay buffer;
        with ``two_step`` the root must hold what the step before carried."""
        self._compute(tensordict, tensordict.get("next"))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        dev = observation_spec.device
        n_cam = len(self.detection_keys)
        observation_spec[self.detection_change_key] = Unbounded(
            (*observation_spec.shape, n_cam), dtype=torch.float32, device=dev
        )
        observation_spec[self.joint_step_key] = Unbounded(
            (*observation_spec.shape, self._step_dim), dtype=torch.float32, device=dev
        )
        if self.two_step:
            n_joints = observation_spec[self.joints_key].shape[-1]
            for key, tail in (
                (self.detection_before_key, (n_cam, 2)),
                (self.joints_before_key, (n_joints,)),
                (self.two_step_change_key, (n_cam,)),
                (self.two_step_norm_key, (self._step_dim,)),
            ):
                observation_spec[key] = Unbounded(
                    (*observation_spec.shape, *tail), dtype=torch.float32, device=dev
                )
        return observation_spec
