"""Loss curves drawn into a numpy image and written with OpenCV (matplotlib is not a dependency)."""

from pathlib import Path

import cv2
import numpy as np

# BGR, distinguishable on white
COLORS = ((40, 40, 40), (180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140))
FLOOR = 1e-6  # log-scale floor: a term that is exactly zero is drawn at the bottom


def write_loss_curve(rows: list[dict], terms: list[str], path: Path, width: int = 900, height: int = 520) -> Path:
    """One line per term over `step`, log-scaled y axis, with a legend; `rows` are metrics lines."""
    left, right, top, bottom = 70, 170, 30, 50
    image = np.full((height, width, 3), 255, dtype=np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    steps = np.array([r["step"] for r in rows], dtype=np.float64)
    series = {t: np.log10(np.maximum([float(r.get(t, np.nan)) for r in rows], FLOOR)) for t in terms}
    finite = np.concatenate([v[np.isfinite(v)] for v in series.values()] or [np.zeros(1)])
    lo, hi = (np.floor(finite.min()), np.ceil(finite.max())) if finite.size else (0.0, 1.0)
    hi = max(hi, lo + 1)
    x0, x1 = (steps.min(), steps.max()) if len(steps) else (0.0, 1.0)
    x1 = max(x1, x0 + 1)
    plot_w, plot_h = width - left - right, height - top - bottom

    def px(step, value):
        x = left + (step - x0) / (x1 - x0) * plot_w
        y = top + (hi - value) / (hi - lo) * plot_h
        return np.stack([x, y], axis=-1).round().astype(np.int32)

    cv2.rectangle(image, (left, top), (left + plot_w, top + plot_h), (0, 0, 0), 1)
    for decade in np.arange(lo, hi + 1):
        y = int(px(np.array(x0), np.array(decade))[1])
        cv2.line(image, (left, y), (left + plot_w, y), (225, 225, 225), 1)
        cv2.putText(image, f"1e{int(decade)}", (8, y + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for k in range(5):
        step = x0 + (x1 - x0) * k / 4
        x = int(px(np.array(step), np.array(lo))[0])
        cv2.line(image, (x, top + plot_h), (x, top + plot_h + 4), (0, 0, 0), 1)
        cv2.putText(image, f"{step:.0f}", (x - 12, top + plot_h + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, "step", (left + plot_w // 2 - 14, height - 10), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, "loss (log10)", (left, top - 10), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (term, values) in enumerate(series.items()):
        color = COLORS[k % len(COLORS)]
        ok = np.isfinite(values)
        points = px(steps[ok], values[ok])
        if len(points) > 1:
            cv2.polylines(image, [points.reshape(-1, 1, 2)], False, color, 2 if term == "total" else 1, cv2.LINE_AA)
        elif len(points) == 1:
            cv2.circle(image, tuple(int(v) for v in points[0]), 3, color, -1)
        y = top + 20 + 22 * k
        cv2.line(image, (width - right + 12, y - 4), (width - right + 36, y - 4), color, 2)
        cv2.putText(image, term, (width - right + 42, y), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    path = Path(path)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"{path}: could not write the loss-curve PNG")
    return path
