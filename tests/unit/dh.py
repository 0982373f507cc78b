"""Independent Piper forward kinematics from piper_sdk's modified-DH table (amp_ros.md §2.4).

Nothing here uses Pinocchio or the project's URDFs: it is the reference the tests compare against.
"""

import numpy as np

# (a mm, alpha rad, theta offset deg new (dh_is_offset=1), theta offset deg old, d mm)
DH = [
    (0.0, 0.0, 0.0, 0.0, 123.0),
    (0.0, -np.pi / 2, -172.22, -174.22, 0.0),
    (285.03, 0.0, -102.78, -100.78, 0.0),
    (-21.98, np.pi / 2, 0.0, 0.0, 250.75),
    (0.0, -np.pi / 2, 0.0, 0.0, 0.0),
    (0.0, np.pi / 2, 0.0, 0.0, 91.0),
]
VARIANT_OFFSETS = {"piper-2026": 2, "piper-2025": 3}


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*np.shape(a), 4, 4))
    out[..., 0, 0] = 1
    out[..., 1, 1], out[..., 1, 2], out[..., 2, 1], out[..., 2, 2] = c, -s, s, c
    out[..., 3, 3] = 1
    return out


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*np.shape(a), 4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1
    out[..., 3, 3] = 1
    return out


def _trans(x=0.0, z=0.0, n=1):
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, 0, 3] = x
    out[:, 2, 3] = z
    return out


def dh_flange(q: np.ndarray, variant: str) -> np.ndarray:
    """T_base_link6 [N, 4, 4] in metres for joint angles q [N, 6] (rad)."""
    q = np.atleast_2d(q)
    n = len(q)
    col = VARIANT_OFFSETS[variant]
    T = np.tile(np.eye(4), (n, 1, 1))
    for i, row in enumerate(DH):
        a, alpha, off, d = row[0] / 1000, row[1], np.deg2rad(row[col]), row[4] / 1000
        Ti = _rot_x(np.full(n, alpha)) @ _trans(x=a, n=n) @ _rot_z(q[:, i] + off) @ _trans(z=d, n=n)
        T = T @ Ti
    return T
