"""docs/api.md's code runs as written: the public API used from Python."""

from __future__ import annotations

import os
import re
import runpy
from pathlib import Path

ROOT = Path(__file__).parent.parent


def test_docs_api_page_runs(tmp_path, capsys):
    code = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "api.md").read_text(), re.S)
    assert code is not None
    cwd = os.getcwd()
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    os.chdir(tmp_path)
    script = tmp_path / "api_page.py"
    script.write_text(code.group(1))
    try:
        runpy.run_path(str(script))
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 3
    assert (tmp_path / "runs" / "api-s1" / "best.json").is_file()
    assert (tmp_path / "runs" / "api-s2" / "best.json").is_file()
