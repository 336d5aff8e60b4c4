"""The numpy shim for the real Duckietown simulator: needed, and sufficient.

Runs only where the simulator is installed (the ``duckietown`` extra, in its own venv).
"""

import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip(
    "gym_duckietown",
    reason="the Duckietown simulator (duckietown extra) is not installed in this venv",
)
pytestmark = pytest.mark.duckietown

STEP = textwrap.dedent("""
    import os, sys
    os.environ.pop("DISPLAY", None)
    if sys.argv[1] == "shim":
        from torchrl_upms.envs.duckietown_compat import apply_numpy_shim
        assert apply_numpy_shim() and not apply_numpy_shim()  # applied once
    from gym_duckietown.envs import DuckietownEnv
    env = DuckietownEnv(map_name="loop_empty", camera_width=80, camera_height=60,
                        domain_rand=False, seed=0)
    env.reset()
    for _ in range(5):
        obs, reward, done, info = env.step([0.3, 0.0])
    print("stepped", obs.shape)
""")


def run(mode: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    return subprocess.run(
        [sys.executable, "-c", STEP, mode], capture_output=True, text=True, timeout=300, env=env
    )


@pytest.mark.e2e
@pytest.mark.timeout(600)
class TestNumpyShim:
    def test_needed(self):
        import numpy as np

        if tuple(int(v) for v in np.__version__.split(".")[:2]) < (1, 24):
            pytest.skip(f"numpy {np.__version__} < 1.24 does not need the shim")
        result = run("plain")
        assert result.returncode != 0
        assert "inhomogeneous" in result.stderr

    def test_sufficient(self):
        result = run("shim")
        assert result.returncode == 0, result.stderr[-2000:]
        assert "stepped (60, 80, 3)" in result.stdout
