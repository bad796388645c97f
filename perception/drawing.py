"""Drawing a detection on a frame, for figures, the live page and checks."""

from __future__ import annotations

import math

import cv2
import numpy as np

from perception.basket import Detection


def draw_detection(
    rgb: np.ndarray, det: Detection, color: tuple[int, int, int] = (0, 255, 0)
) -> np.ndarray:
    """A copy of ``rgb`` with the box, centroid and numbers drawn (for figures and checks)."""
    out = np.ascontiguousarray(rgb.copy())
    if det.found and det.bbox is not None and det.centroid is not None:
        x, y, w, h = det.bbox
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), color, 1)
        cv2.drawMarker(
            out, (int(det.centroid[0]), int(det.centroid[1])), color, cv2.MARKER_CROSS, 5
        )
        text = f"{math.degrees(det.bearing):+.1f}deg {det.distance or 0.0:.2f}m"
        scale = 0.3 if out.shape[0] < 200 else 0.45
        cv2.putText(out, text, (2, out.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1)
    return out
