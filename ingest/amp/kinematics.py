"""Piper forward kinematics with Pinocchio on the URDFs the project ships (`urdf/`).

`piper-2026` follows agx_arm_urdf (firmware ≥ S-V1.6-3, ≡ SDK DH "new"); `piper-2025` follows
Piper_ros_moveit (older firmware, ≡ SDK DH "old"). They differ by about 1 cm (amp_ros.md §2.6).
"""

from functools import cache
from importlib import resources

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

FLANGE_FRAME = "link6"


class PiperKinematics:
    def __init__(self, variant: str) -> None:
        urdf = resources.files("ingest.amp").joinpath("urdf", f"{variant}.urdf")
        with resources.as_file(urdf) as path:
            self.model = pin.buildModelFromUrdf(str(path))
        self.variant = variant
        self._flange = self.model.getFrameId(FLANGE_FRAME)
        self.lower = np.array(self.model.lowerPositionLimit, dtype=np.float64)
        self.upper = np.array(self.model.upperPositionLimit, dtype=np.float64)
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]

    def flange_poses(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """`q[N, 6]` (rad) → `T_base_flange[N, 4, 4]`."""
        q = np.asarray(q, dtype=np.float64)
        out = np.empty((len(q), 4, 4))
        # Data per call: episodes may run on threads side by side, and FK writes into it.
        model, data, frame = self.model, self.model.createData(), self._flange
        # Pinocchio has no batched FK in Python; one C++ call per row keeps this ~µs per frame.
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(model, data, qi)
            out[i] = data.oMf[frame].homogeneous
        return out


@cache
def piper(variant: str) -> PiperKinematics:
    return PiperKinematics(variant)
