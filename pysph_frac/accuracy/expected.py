"""The accuracy a scene can expect at its resolution, from the study's measurements.

``measured.json`` holds the full tier's resolution series of `pysph-frac accuracy`
(the error of each benchmark against its resolution, at the base settings; the run is
described in docs/accuracy.md).  ``pysph-frac check`` interpolates it (linearly in
log-log, inside the measured range only) at the scene's own resolution.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from typing import Any

import numpy as np


@cache
def measured() -> dict[str, Any]:
    """The stored series: benchmark -> {"res": [...], "error": [...], ...}."""
    text = resources.files(__package__).joinpath("measured.json").read_text("utf-8")
    return json.loads(text)


def interpolate(benchmark: str, res: float) -> float | None:
    """The signed relative error at resolution `res`, interpolated in log-log between
    the measured points of the same sign; None outside the measured range."""
    s = measured()[benchmark]
    r = np.asarray(s["res"], float)
    e = np.asarray(s["error"], float)
    if not (r.min() <= res <= r.max()):
        return None
    k = int(np.searchsorted(r, res))
    if r[k] == res:
        return float(e[k])
    r0, r1, e0, e1 = r[k - 1], r[k], e[k - 1], e[k]
    if e0 * e1 <= 0:      # a sign change: linear
        return float(e0 + (e1 - e0) * (res - r0) / (r1 - r0))
    w = math.log(res / r0) / math.log(r1 / r0)
    return float(math.copysign(math.exp((1 - w) * math.log(abs(e0))
                                         + w * math.log(abs(e1))), e0))


def expected_lines(scene: Any) -> list[str]:
    """What `check` prints about the accuracy of a scene at its resolution."""
    out = []
    fr = getattr(scene, "fracture", None)
    if fr is not None:
        b_dx = fr["spec"].aperture / scene.dx
        e = interpolate("poiseuille", b_dx)
        rng = measured()["poiseuille"]["res"]
        if e is None:
            out.append(f"expected accuracy: the aperture is {b_dx:.3g} dx, outside the "
                       f"measured range of the flux error ({rng[0]}-{rng[-1]} dx)")
        else:
            out.append(f"expected accuracy: flux between the walls {100 * e:+.1f} % at "
                       f"b/dx = {b_dx:.3g} (Poiseuille, measured at b/dx = "
                       f"{', '.join(str(v) for v in rng)}; docs/accuracy.md)")
    return out
