"""Doctests of modules that need an optional extra skip, with the reason, where it is absent."""

import importlib.util

import pytest

EXTRA_MODULES = {"car_racing.py": ("Box2D", "box2d")}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if type(item).__name__ != "DoctestItem":
            continue
        needs = EXTRA_MODULES.get(item.path.name)
        if needs and importlib.util.find_spec(needs[0]) is None:
            reason = f"{needs[0]} (the {needs[1]} extra) is not installed in this venv"
            item.add_marker(pytest.mark.skip(reason=reason))
