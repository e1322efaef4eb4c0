"""README.md's figure block is the one the last ``make bench`` run wrote (issue 16).

bench/run_all.py writes BENCHMARKS.md and, from it, the README's block between the
``bench:begin`` / ``bench:end`` markers (bench/readme_figures.py). A README edited by
hand, or a BENCHMARKS.md regenerated without its README block, fails here.
"""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import readme_figures as R  # noqa: E402

BENCH = (ROOT / "BENCHMARKS.md").read_text()
README = (ROOT / "README.md").read_text()


def test_readme_block_is_from_benchmarks():
    assert R.block(README) == R.summary(BENCH), (
        "README.md's figure block differs from BENCHMARKS.md: run "
        "`python bench/readme_figures.py` (or `make bench`)"
    )


def _figures(text):
    """A few figures of BENCHMARKS.md the block quotes, as they are written there."""
    import re

    pats = [
        r"2 workers vs 1: (\*\*[\d.]+×\*\*)",  # §6 speed-up
        r"Fitted growth exponent[^*]*(\*\*[\d.]+\*\*)",  # §4
        r"(\| \d+% \| \d+% \|)",  # §8: ours and the concave hull, first family
        r"(\| \d/5 \|)",  # §1: a paper experiment's count
    ]
    out = []
    for pat in pats:
        m = re.search(pat, text)
        assert m, f"no figure matching {pat} in BENCHMARKS.md"
        out.append(m.group(1))
    return out


def test_every_figure_of_the_block_follows_benchmarks():
    # a figure changed in BENCHMARKS.md changes the block, wherever it is
    for old in _figures(BENCH):
        assert old in BENCH, old
        bumped = old.translate(str.maketrans("0123456789", "1234567890"))
        changed = BENCH.replace(old, bumped, 1)
        assert R.summary(changed) != R.summary(BENCH), old


def test_missing_figure_is_an_error_naming_it():
    broken = BENCH.replace("2 workers vs 1:", "two workers against one:")
    with pytest.raises(ValueError, match="pipeline speed-up not found"):
        R.summary(broken)


def test_rewrite_replaces_only_the_block():
    text = f"intro\n{R.BEGIN}\nold figures\n{R.END}\noutro\n"
    assert R.rewrite(text, "new") == f"intro\n{R.BEGIN}\nnew\n{R.END}\noutro\n"
    with pytest.raises(ValueError, match=r"no .* block"):
        R.block("no markers here")
