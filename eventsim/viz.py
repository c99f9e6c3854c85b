"""Pictures of the data: depth, semantic labels and events as RGB images (for previews and docs)."""

import cv2
import numpy as np

__all__ = ["CARLA_PALETTE", "colorize_depth", "colorize_semantic", "side_by_side"]

# CARLA 0.9.10+ semantic palette, indexed by class id (the ids of scenes.CLASSES).
CARLA_PALETTE = np.array(
    [
        (0, 0, 0), (70, 70, 70), (100, 40, 40), (55, 90, 80), (220, 20, 60), (153, 153, 153),
        (157, 234, 50), (128, 64, 128), (244, 35, 232), (107, 142, 35), (0, 0, 142), (102, 102, 156),
        (220, 220, 0), (70, 130, 180), (81, 0, 81), (150, 100, 100), (230, 150, 140), (180, 165, 180),
        (250, 170, 30), (110, 190, 160), (170, 120, 50), (45, 60, 150), (145, 170, 100),
    ],
    dtype=np.uint8,
)


def colorize_depth(depth_m: np.ndarray, max_depth_m: float = 1000.0, min_depth_m: float = 1.0) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8 RGB, log scale (near = bright), sky black."""
    d = np.clip(depth_m, min_depth_m, max_depth_m)
    v = 1.0 - np.log(d / min_depth_m) / np.log(max_depth_m / min_depth_m)
    bgr = cv2.applyColorMap(np.round(v * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)
    rgb = bgr[..., ::-1].copy()
    rgb[depth_m >= max_depth_m] = 0
    return rgb


def colorize_semantic(classes: np.ndarray) -> np.ndarray:
    """(H, W) CARLA class ids -> (H, W, 3) uint8 RGB in CARLA's palette (unknown ids black)."""
    ids = np.where(classes < len(CARLA_PALETTE), classes, 0)
    return CARLA_PALETTE[ids]


def side_by_side(*images: np.ndarray, labels: tuple[str, ...] = ()) -> np.ndarray:
    """Concatenate same-height RGB images horizontally, with an optional caption on each."""
    tiles = []
    for i, img in enumerate(images):
        tile = np.ascontiguousarray(np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img)
        if i < len(labels):
            cv2.putText(tile, labels[i], (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    return np.concatenate(tiles, axis=1)
