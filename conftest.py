"""The test session's torch threads, and the doctests of modules that need an optional extra
(they carry its marker, and skip with the reason where the extra is absent).

Tests run torch on one intra-op thread (``OMP_NUM_THREADS=1`` unless set: this process and
every process a test starts, examples, commands and workers, inherit it). The tests' nets and
batches are tiny: more threads only add their synchronisation, and on a machine whose cores
are busy, threads that spin waiting for each other slow each step many times over.
"""

import importlib.util
import os
import tempfile

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch is imported: read at its import
# The command's cached parsers (torchrl_upms.cli.parser_cache) in a folder of this session's,
# not the user's cache: the tests' processes inherit it.
os.environ.setdefault("TORCHRL_UPMS_CACHE", tempfile.mkdtemp(prefix="torchrl_upms_parsers_"))

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))  # were torch imported before

# file: (module it needs, extra/marker)
EXTRA_MODULES = {
    "car_racing.py": ("Box2D", "box2d"),
    "lunar_lander.py": ("Box2D", "box2d"),
    "gym_hil.py": ("gym_hil", "gym_hil"),
    "gym_hil_gym.py": ("gym_hil", "gym_hil"),
    "metadrive.py": ("metadrive", "metadrive"),
    "metadrive_expert.py": ("metadrive", "metadrive"),
    "metadrive_eval.py": ("metadrive", "metadrive"),
    "metadrive_gym.py": ("metadrive", "metadrive"),
    "ray_batched.py": ("ray", "ray"),
}
# Single doctests in other files, by the start of their name: (module it needs, extra/marker).
EXTRA_DOCTESTS = {"torchrl_upms._utils.compat.metadrive_api": ("metadrive", "metadrive")}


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
