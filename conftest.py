"""Doctests of modules that need an optional extra carry its marker, and skip with the reason
where the extra is absent."""

import importlib.util

import pytest

EXTRA_MODULES = {"car_racing.py": ("Box2D", "box2d")}  # file: (module it needs, extra/marker)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if type(item).__name__ != "DoctestItem":
            continue
        needs = EXTRA_MODULES.get(item.path.name)
        if needs is None:
            continue
        module, extra = needs
        item.add_marker(getattr(pytest.mark, extra))
        if importlib.util.find_spec(module) is None:
            reason = f"{module} (the {extra} extra) is not installed in this venv"
            item.add_marker(pytest.mark.skip(reason=reason))
