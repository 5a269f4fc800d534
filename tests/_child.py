"""Environment for a child process that must import the pysph_frac the tests import."""

from __future__ import annotations

import os
from pathlib import Path


def child_env(*extra_path: Path | str) -> dict[str, str]:
    """os.environ with PYTHONPATH led by the folder holding the imported pysph_frac
    (installed or built in place) and then ``extra_path``, whatever the working folder."""
    import pysph_frac

    root = str(Path(pysph_frac.__file__).resolve().parents[1])
    path = [root, *map(str, extra_path), os.environ.get("PYTHONPATH", "")]
    return dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=os.pathsep.join(path))
