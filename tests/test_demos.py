"""Every literate teaching demo (``demos/demo_*.py``) runs and asserts its own result."""
import runpy
from pathlib import Path

import pytest

DEMOS = sorted((Path(__file__).parents[1] / "demos").glob("demo_*.py"))


@pytest.mark.parametrize("path", DEMOS, ids=[p.stem for p in DEMOS])
def test_demo(path, monkeypatch, shared_tmp_path):
    monkeypatch.chdir(shared_tmp_path)
    runpy.run_path(str(path), run_name="__main__")
