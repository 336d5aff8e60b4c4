"""A local Ray cluster on loopback, sized so that the collector's actors fit.

On one machine ``backend="ray"`` needs a running cluster; :func:`start_local_ray` starts one
the safe way: ``address="local"`` (never attach to a cluster someone else left running),
loopback only and no usage stats (set before ``ray`` is imported), no dashboard. It returns
the ``backend_options`` that give each of the ``num_collectors`` actors one CPU, so the
actors fit (asking for more CPUs than the cluster has hangs without an error). On a real
multi-node cluster, call ``ray.init(address="auto")`` yourself instead and size
``remote_configs`` for its nodes.
"""

from __future__ import annotations

import os

from torchrl_upms._utils.compat import ray_temp_dir_options


def start_local_ray(
    num_collectors: int = 2, *, temp_dir: str | None = None, memory: int | None = None
) -> dict:
    """Starts a local Ray cluster of ``num_collectors`` CPUs; returns ``backend_options``.

    Args:
        num_collectors: the actors to fit (one CPU each).
        temp_dir: Ray's session directory (a test's temp dir, say); Ray's default if None.
        memory: bytes of memory to reserve per actor (None: no reservation).

    Returns:
        ``{"remote_configs": {"num_cpus": 1, ...}}`` for the collector's ``backend_options``.
        Call ``ray.shutdown()`` when done.

    Raises:
        ImportError: ray is not installed (the ``ray`` extra).
    """
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # bind loopback, not the host's IP
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    try:
        import ray
    except ImportError as err:
        raise ImportError("backend='ray' needs ray: install the ray extra.") from err
    ray.init(
        address="local",
        num_cpus=int(num_collectors),
        include_dashboard=False,
        log_to_driver=False,
        **ray_temp_dir_options(temp_dir),
    )
    remote = {"num_cpus": 1}
    if memory is not None:
        remote["memory"] = int(memory)
    return {"remote_configs": remote}
