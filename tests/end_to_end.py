"""Which rules train end to end in the default test suite: three representative ones (the
paper's UPMS, HG-DAgger's takeover, ThriftyDAgger with a model of its own); every other rule's
end-to-end training is marked ``e2e`` and runs in CI (``-m e2e``), with the same assertions."""

import pytest

REPRESENTATIVE = ("upms", "hg-dagger", "thrifty-dagger")


def rule_params(names) -> list:
    """``names`` as ``pytest.param``s, the non-representative ones marked ``e2e``."""
    return [
        pytest.param(name, marks=() if name in REPRESENTATIVE else pytest.mark.e2e)
        for name in names
    ]
