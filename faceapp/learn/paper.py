"""The paper's own figures (Heisler & Becker-Asano, HRI 2024 Companion), which every evaluation is
set beside: kept apart from the code that computes ours so that neither can drift into the other."""
from __future__ import annotations

PAPER_ACTUATORS: dict[str, int] = {
    "upper_eyelid_down": 1, "lower_eyelid_up": 4, "eyebrow_up": 5, "eyebrow_shrink": 6,
    "mouth_corner_up": 7, "mouth_corner_back": 8, "lip_shrink": 9, "lips_open": 10, "jaw_down": 11,
}
"""The paper's actuator numbers (Fig. 1) of the A-Lab layout, which the simulated head shares."""

PAPER_RMSE: dict[str, dict[int, float]] = {
    "aus+lr": {1: 43.04, 4: 49.68, 5: 58.47, 6: 49.26, 7: 38.65, 8: 64.04, 9: 67.56, 10: 59.70, 11: 22.54},
    "aus+mlp": {1: 39.74, 4: 44.40, 5: 57.10, 6: 45.12, 7: 35.44, 8: 63.11, 9: 65.31, 10: 55.84, 11: 22.49},
    "landmarks+lr": {1: 23.66, 4: 34.05, 5: 27.47, 6: 29.53, 7: 36.91, 8: 50.72, 9: 42.58, 10: 41.06,
                     11: 9.90},
    "distances+lr": {1: 20.46, 4: 33.14, 5: 21.73, 6: 23.99, 7: 29.94, 8: 39.87, 9: 29.30, 10: 33.45,
                     11: 9.26},
}
"""Heisler & Becker-Asano (2024), Table 2: test RMSE on 0-255 by actuator number, keyed by the
configuration keys of :data:`faceapp.learn.evaluation.CONFIGURATIONS`."""

PAPER_KEYS: tuple[str, ...] = tuple(PAPER_RMSE)
"""The paper's four configurations, in the order of its Table 2."""

PAPER_MEAN_BASELINE = 73.6
"""RMSE of predicting the mean of a uniform 0-255 target (255 / sqrt(12))."""
