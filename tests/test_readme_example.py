"""The README's example of building runs in code, run as it stands there."""
import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def _example() -> str:
    text = README.read_text()
    section = text[text.index("## Building runs in code"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.known_violation("intent", "the paper's law (its experiment reproduced) walks the cart back"
                                       " after a push: README, issue 14")
def test_the_readme_example_runs_and_settles_within_the_papers_times():
    code = _example()
    assert len(code.strip().splitlines()) <= 14  # a short example, as promised
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {})
    settled = {float(a): float(b) for a, b in re.findall(r"L_p = ([\d.]+) m: settled ([\d.]+) s", out.getvalue())}
    assert set(settled) == {1.2, 2.5}, out.getvalue()
    # the paper's adaptive controller: 1.59 s on the short cable, 2.12 s on the long one;
    # a swing of the pendulum itself (about half its period) is the least an impulse takes
    assert 0.5 < settled[1.2] <= 1.59
    assert 0.7 < settled[2.5] <= 2.12
    assert settled[2.5] > settled[1.2]  # the longer pendulum is the slower
