"""Forward kinematics of one arm with Pinocchio, from the URDF a robot entry names (as `ingest.amp.kinematics`
does for the Piper's shipped URDFs): the tool frame's pose in the URDF's root frame per frame."""

from functools import cache

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ingest.lerobot.errors import KinematicsError


class ArmKinematics:
    def __init__(self, urdf: str, tool_frame: str, joints: tuple[str, ...]) -> None:
        try:
            self.model = pin.buildModelFromUrdf(urdf)
        except (RuntimeError, ValueError, OSError) as exc:
            raise KinematicsError(f"URDF {urdf} cannot be read: {exc}") from exc
        if not self.model.existFrame(tool_frame):
            frames = ", ".join(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)
            raise KinematicsError(f"URDF {urdf} has no frame {tool_frame!r} (tool_frame); its links: {frames}")
        self.tool = self.model.getFrameId(tool_frame)
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        missing = [j for j in joints if j not in names]
        if missing:
            raise KinematicsError(f"URDF {urdf} has no joint {missing[0]!r} (joints); its joints: {', '.join(names)}")
        self.slots = [self.model.joints[self.model.getJointId(j)].idx_q for j in joints]
        for j in joints:
            if self.model.joints[self.model.getJointId(j)].nq != 1:
                raise KinematicsError(f"URDF {urdf}: joint {j!r} is not a single revolute or prismatic joint")

    def tool_poses(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """`q[N, len(joints)]` (rad, m) → `T_root_tool[N, 4, 4]`; the URDF's other joints stay at 0."""
        full = np.zeros((len(q), self.model.nq))
        full[:, self.slots] = q
        out = np.empty((len(q), 4, 4))
        data = self.model.createData()  # per call: episodes may run side by side on threads
        for i, qi in enumerate(full):
            pin.framesForwardKinematics(self.model, data, qi)
            out[i] = data.oMf[self.tool].homogeneous
        return out


@cache
def arm_kinematics(urdf: str, tool_frame: str, joints: tuple[str, ...]) -> ArmKinematics:
    return ArmKinematics(urdf, tool_frame, joints)
