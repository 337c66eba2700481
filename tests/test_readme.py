"""The README's shown command output is what the commands print (``scripts/readme-examples.py``
rewrites it with ``--write``): each shown block is run and compared, numbers at the shown
precision."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from conftest import ROOT

spec = importlib.util.spec_from_file_location(
    "readme_examples", ROOT / "scripts/readme-examples.py"
)
readme = sys.modules.setdefault("readme_examples", importlib.util.module_from_spec(spec))
spec.loader.exec_module(readme)
EXAMPLES = readme.examples(readme.README.read_text())


def test_the_readme_has_shown_output_and_the_comparison_can_fail():
    assert len(EXAMPLES) >= 1 and all(ex.command[0] == "ecnn" and ex.shown for ex in EXAMPLES)
    printed = "q 0.8888 at (272.5, 215.5) px, angle -1.124 rad"
    assert readme.differences("q 0.889 at (272.5, 215.5) px, angle -1.12 rad", printed) == []
    assert readme.differences("q 0.888 at (272.5, 215.5) px, angle -1.12 rad", printed)
    assert readme.differences("q 0.889 at (272.5, 215.5) mm, angle -1.12 rad", printed)
    assert readme.differences("q 0.889 at (272.5, 215.5) px", printed)
    assert readme.differences("one line", "one line\nand another")


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda ex: " ".join(ex.command[:2]))
def test_shown_output_is_what_the_command_prints(example):
    diffs = readme.differences(example.shown, readme.run(example.command))
    assert not diffs, "stale README block (scripts/readme-examples.py --write):\n" + "\n".join(
        diffs
    )
