"""Pictures of the scene from PyBullet's CPU renderer (works headless, in DIRECT mode)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as pb


def render(
    client: int,
    target_m: np.ndarray,
    width_px: int = 640,
    height_px: int = 400,
    distance_m: float = 1.6,
    yaw_deg: float = 35.0,
    pitch_deg: float = -25.0,
) -> np.ndarray:
    """RGB image (height, width, 3) uint8 of the scene looking at ``target_m``."""
    view = pb.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=[float(target_m[0]), float(target_m[1]), float(target_m[2])],
        distance=distance_m,
        yaw=yaw_deg,
        pitch=pitch_deg,
        roll=0.0,
        upAxisIndex=2,
        physicsClientId=client,
    )
    proj = pb.computeProjectionMatrixFOV(
        fov=60.0, aspect=width_px / height_px, nearVal=0.05, farVal=20.0, physicsClientId=client
    )
    _, _, rgba, _, _ = pb.getCameraImage(
        width_px,
        height_px,
        view,
        proj,
        renderer=pb.ER_TINY_RENDERER,
        lightDirection=[0.5, -0.3, 1.0],
        shadow=1,
        physicsClientId=client,
    )
    return np.reshape(np.asarray(rgba, dtype=np.uint8), (height_px, width_px, 4))[:, :, :3]


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an RGB uint8 image as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, image)
    return path
