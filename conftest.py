"""Doctests of modules that need an optional extra carry its marker, and skip with the reason
where the extra is absent."""

import importlib.util

import pytest

# file: (module it needs, extra/marker)
EXTRA_MODULES = {
    "car_racing.py": ("Box2D", "box2d"),
    "gym_hil.py": ("gym_hil", "gym_hil"),
    "gym_hil_gym.py": ("gym_hil", "gym_hil"),
    "metadrive.py": ("metadrive", "metadrive"),
    "metadrive_expert.py": ("metadrive", "metadrive"),
    "metadrive_gym.py": ("metadrive", "metadrive"),
    "ray_batched.py": ("ray", "ray"),
}
# Single doctests in other files, by the start of their name: (module it needs, extra/marker).
EXTRA_DOCTESTS = {"torchrl_upms._utils.compat.metadrive_": ("metadrive", "metadrive")}


def _needs(item):
    needs = EXTRA_MODULES.get(item.path.name)
    if needs is not None:
        return needs
    return next((v for k, v in EXTRA_DOCTESTS.items() if item.name.startswith(k)), None)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if type(item).__name__ != "DoctestItem":
            continue
        needs = _needs(item)
        if needs is None:
            continue
        module, extra = needs
        item.add_marker(getattr(pytest.mark, extra))
        if importlib.util.find_spec(module) is None:
            reason = f"{module} (the {extra} extra) is not installed in this venv"
            item.add_marker(pytest.mark.skip(reason=reason))
