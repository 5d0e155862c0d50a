"""Rewrite the README's option table from DeformConfig's declarations (python scripts/options_table.py).

The table sits between the markers below; tests/test_config.py fails while it is out of date.
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without an install too

from mideform.config import options_markdown  # noqa: E402

BEGIN, END = "<!-- options: begin (scripts/options_table.py) -->", "<!-- options: end -->"


def updated(text: str) -> str:
    """The README text with the table between the markers replaced by the current one."""
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{options_markdown()}{END}{tail}"


if __name__ == "__main__":
    readme = ROOT / "README.md"
    readme.write_text(updated(readme.read_text()))
    print(f"{readme}: option table rewritten")
