"""Stage ``gui``: frames per second of the camera view while sliders move.

The operator window runs offscreen on the simulated head with its camera on real time; a timer
drags the sliders (50 moves per second, sent through the rate-limited ``sim`` transport) while the
frames the view draws are counted.  Once with the ``sim`` extractor (ground truth, the cost of the
window itself) and once with ``dlib68`` when it is installed.  Qt is imported only inside
:func:`run`.
"""
from __future__ import annotations


def run(quick: bool = False) -> list[dict]:
    from faceapp.plugins import registries
    from faceapp.hardware.rig import DEFAULT_HEAD

    reg = registries()
    if DEFAULT_HEAD not in reg.heads or "sim" not in reg.frame_sources:
        return []
    from faceapp.gui.measure import measure_view_fps

    rows = []
    seconds = 2.0 if quick else 5.0
    for extractor in ("sim", "dlib68"):
        if extractor not in reg.extractors or reg.extractors.get(extractor).available():
            continue
        m = measure_view_fps(DEFAULT_HEAD, "sim", extractor, seconds=seconds, reg=reg)
        rows.append({"stage": "gui", "what": f"camera view, sliders moving (sim camera + {extractor})",
                     "median_ms": m["median_interval_ms"], "runs": m["frames"], "fps": round(m["fps"], 1),
                     "camera_fps": round(m["camera_fps"], 1), "extractor_ms": round(m["extractor_ms"], 2),
                     "poses_sent": m["poses_sent"], "seconds": round(m["seconds"], 2)})
    return rows
