"""What a cheap real camera does to a frame that the renderer never does."""

from __future__ import annotations

import cv2
import numpy as np


def camera_model(
    rgb: np.ndarray,
    rng: np.random.Generator,
    *,
    white_balance: float = 0.15,
    gamma: tuple[float, float] = (0.8, 1.25),
    blur_sigma: float = 0.6,
    noise: float = 4.0,
    jpeg_quality: int = 75,
    gains: tuple[float, float, float] | None = None,
) -> np.ndarray:
    """``rgb`` as a cheap real camera might give it, which the renderer never does: each
    channel's gain off by up to ``white_balance`` (or the given ``gains``: one camera's
    fixed error), a gamma drawn in ``gamma``, a 3x3 blur of ``blur_sigma`` pixels (0: none),
    Gaussian noise of ``noise`` grey levels, JPEG."""
    img = rgb.astype(np.float32) / 255.0
    drawn = rng.uniform(1.0 - white_balance, 1.0 + white_balance, size=3)
    img *= np.asarray(drawn if gains is None else gains, dtype=np.float32)
    img = np.clip(img, 0.0, 1.0) ** float(rng.uniform(*gamma))
    if blur_sigma > 0.0:
        img = cv2.GaussianBlur(img, (3, 3), blur_sigma)
    img = img * 255.0 + rng.normal(0.0, noise, size=img.shape).astype(np.float32)
    out = np.clip(img, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
    )
    decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
    if decoded is None:
        raise OSError("JPEG round trip of a camera frame failed")
    return cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
