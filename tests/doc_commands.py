"""The shell command lines quoted in a doc, as a reader would type them; the docs tests
(test_documented_commands.py, test_documented_examples.py) pick their commands from these."""

import re
import shlex
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHELL_BLOCK = re.compile(r"```(?:bash|sh|shell)?\n(.*?)```", flags=re.S)
ANY_BLOCK = re.compile(r"```.*?```", flags=re.S)
INLINE_CODE = re.compile(r"`([^`\n]+(?:\n[^`\n]+)*)`")


def shell_lines(doc: Path, inline: bool = False) -> Iterator[str]:
    """Each line of ``doc``'s shell blocks (```bash, ```sh, ```shell or unlabelled): line
    continuations joined, comment lines dropped, ``$NAME`` replaced by the block's own
    ``NAME="value"`` (as the shell would). With ``inline``, then each inline code span
    (`` `...` ``) outside the code blocks, a line break inside it read as a space: the commands
    quoted in prose and tables."""
    text = doc.read_text()
    for block in SHELL_BLOCK.findall(text):
        variables: dict[str, str] = {}  # the block's own NAME=value assignments
        for line in block.replace("\\\n", " ").splitlines():
            line = line.strip()
            if line.startswith("#"):
                continue
            for name, value in re.findall(r"(?:^|;\s*)([A-Z_]+)=(\"[^\"]*\"|\S+)", line):
                variables[name] = shlex.split(value)[0]
            for name, value in variables.items():
                line = line.replace(f"${name}", value)
            yield line
    if inline:
        for span in INLINE_CODE.findall(ANY_BLOCK.sub("", text)):
            yield " ".join(span.split())
