"""Every file the code, the docs and the tests name exists (issue 24, item 8): a docstring
that sends a reader to a file that is not in the repository is a dead end.

It reads src/, docs/, tests/, examples/, benchmarks/ and README.md for paths of the
project's own kinds (docs/*.md, examples/*.py, scenarios/*.toml, benchmarks/*.py|md,
tests/*.py) and for bare upper-case *.md names, and checks each against the checkout."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PATH = re.compile(r"(?<![\w./-])((?:docs|examples|scenarios|benchmarks|tests)/[\w./-]+\."
                  r"(?:md|py|toml|json))")
BARE = re.compile(r"(?<![\w./-])([A-Z][A-Z_]+\.md)\b")


def _texts():
    for folder in ("src", "docs", "tests", "examples", "benchmarks"):
        for p in (ROOT / folder).rglob("*"):
            if p.suffix in (".py", ".md", ".toml") and p.is_file():
                yield p, p.read_text(errors="replace")
    yield ROOT / "README.md", (ROOT / "README.md").read_text()


def test_every_named_file_exists():
    missing = []
    for path, text in _texts():
        for m in PATH.finditer(text):
            name = m.group(1).rstrip(".")
            if "*" not in name and not (ROOT / name).exists():
                missing.append(f"{path.relative_to(ROOT)}: {name}")
        for m in BARE.finditer(text):
            if not (ROOT / m.group(1)).exists():
                missing.append(f"{path.relative_to(ROOT)}: {m.group(1)}")
    assert not missing, "\n".join(missing)
