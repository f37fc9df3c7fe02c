"""The README's "Use it on your own env" snippet runs as written (on a smaller frame budget)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_snippet_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1, "the README should hold exactly one python snippet"
    code = blocks[0].replace("total_frames=5000", "total_frames=1000")
    assert code != blocks[0], "the snippet's frame budget changed; update this test"
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    printed = capsys.readouterr().out
    assert re.search(r"reward/step -?\d+\.\d+\s+effective options \d\.\d\d\s+duration", printed)
