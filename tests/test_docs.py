"""Documentation stays true to the code."""

from pathlib import Path

import pytest

from pysph_frac.scene import schema_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "scene_reference.md"


def test_scene_reference_is_current():
    if not DOC.exists():
        pytest.skip("docs/ not available (installed package only)")
    text = DOC.read_text(encoding="utf-8")
    body = text.split("is in README.md.\n\n", 1)[1]
    assert body.rstrip() == schema_markdown().rstrip(), (
        "docs/scene_reference.md is stale: regenerate it from scene.schema_markdown()")
