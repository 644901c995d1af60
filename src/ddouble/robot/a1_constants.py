"""Unitree A1 constants: leg order, joint names, frames, limits and nominal poses.

One leg order is used by the whole code base: ``LEGS = (FL, FR, RL, RR)`` (pinocchio's
order when it loads ``pybullet_data/a1/a1.urdf``).  The paper calls the hind legs BL / BR;
``PAPER_LEG_NAMES`` maps index to the paper's names.  Joint vectors are 12-long, leg-major,
``(abduction, hip, knee)`` per leg.  SI units everywhere (m, rad, N, N·m, kg, s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

LEGS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
PAPER_LEG_NAMES: tuple[str, ...] = ("FL", "FR", "BL", "BR")
N_LEGS = 4
N_JOINTS = 12
JOINTS_PER_LEG = ("abduction", "hip", "knee")

#: URDF joint names in the code base's joint order.
JOINT_NAMES: tuple[str, ...] = tuple(
    f"{leg}_{part}_joint" for leg in LEGS for part in ("hip", "upper", "lower")
)
#: URDF frames at the centre of each foot sphere.
FOOT_FRAMES: tuple[str, ...] = tuple(f"{leg}_toe" for leg in LEGS)
BASE_LINK = "trunk"
FOOT_RADIUS_M = 0.02

#: Motor torque limit of the A1 (the URDF's 20/55 N·m effort limits are not the motor's).
TORQUE_LIMIT_NM = 33.5
#: Joint position limits from the URDF, per leg (abduction, hip, knee), rad.
JOINT_LOWER_RAD = np.tile([-0.802851455917, -1.0471975512, -2.69653369433], N_LEGS)
JOINT_UPPER_RAD = np.tile([0.802851455917, 4.18879020479, -0.916297857297], N_LEGS)
#: Joint velocity limits from the URDF, rad/s.
JOINT_VELOCITY_LIMIT_RAD_S = np.tile([52.4, 28.6, 28.6], N_LEGS)

#: Geometry (URDF): hip joint positions in the base frame, offsets and link lengths.
HIP_OFFSETS_IN_BASE_M = np.array(
    [[0.183, 0.047, 0.0], [0.183, -0.047, 0.0], [-0.183, 0.047, 0.0], [-0.183, -0.047, 0.0]]
)
#: Lateral offset of the thigh from the abduction axis, with sign per leg (left +, right −).
THIGH_OFFSET_M = 0.08505
LEG_SIDE_SIGN = np.array([1.0, -1.0, 1.0, -1.0])
THIGH_LENGTH_M = 0.2
CALF_LENGTH_M = 0.2

TOTAL_MASS_KG = 12.458
GRAVITY_M_S2 = 9.81

#: Nominal standing joint angles (abduction, hip, knee) per leg, rad.
STAND_JOINT_ANGLES_RAD = np.tile([0.0, 0.8, -1.6], N_LEGS)
#: Default body height above the ground while walking, m (trunk origin).
NOMINAL_BODY_HEIGHT_M = 0.28


def urdf_path() -> Path:
    """Path of ``a1/a1.urdf`` inside ``pybullet_data``.

    Raises:
        FileNotFoundError: when pybullet_data is missing or does not contain the A1.
    """
    try:
        import pybullet_data
    except ImportError as exc:  # pragma: no cover - pybullet is a core dependency
        raise FileNotFoundError(
            "pybullet_data is not installed; install ddouble's dependencies (make test)"
        ) from exc
    path = Path(pybullet_data.getDataPath()) / "a1" / "a1.urdf"
    if not path.is_file():
        raise FileNotFoundError(f"A1 URDF not found at {path}; reinstall pybullet==3.2.7")
    return path
