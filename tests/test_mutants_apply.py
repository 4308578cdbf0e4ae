"""The mutation run's mutants (tools/mutate/mutants.py, docs/mutation.md) still apply: each edit's
text occurs exactly once in its file, so `make mutate` mutates what it says it does."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools" / "mutate"))

from mutants import MUTANTS  # noqa: E402


@pytest.mark.parametrize("mutant", MUTANTS, ids=lambda m: m.name)
def test_every_edit_of_the_mutant_occurs_once(mutant):
    text = (ROOT / mutant.path).read_text(encoding="utf-8")
    for old, new in mutant.edits:
        assert text.count(old) == 1, f"{mutant.name}: {old!r} occurs {text.count(old)} times in {mutant.path}"
        assert new != old
