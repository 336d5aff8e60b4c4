"""torchrl's private or undocumented attributes: a tensor storage's tensordict, a process
collector's workers, a ``RayCollector``'s actors, a wrapper's library env (written for
torchrl 0.14.1).

Examples:
    >>> from torchrl.envs import GymEnv
    >>> type(wrapped_env(GymEnv("Pendulum-v1")).unwrapped).__name__
    'PendulumEnv'
"""

from __future__ import annotations

from typing import Any

from torchrl_upms._utils.compat.read import read


def storage_tensordict(storage: Any) -> Any:
    """The tensordict a TorchRL tensor storage (``LazyTensorStorage``, ``LazyMemmapStorage``)
    writes into: every key at the full capacity ``[max_size, ...]`` (memory-mapped for a memmap
    storage); None before the first write.

    Wraps ``TensorStorage._storage`` (torchrl 0.14.1): the public API gives rows only
    (indexing the storage gathers a copy of them). On an upgrade that renames it: read the new
    attribute, or the tensors of the storage's ``state_dict()``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(8))
        >>> storage_tensordict(buffer.storage) is None
        True
        >>> _ = buffer.extend(TensorDict({"obs": torch.zeros(3, 2)}, [3]))
        >>> storage_tensordict(buffer.storage)["obs"].shape
        torch.Size([8, 2])
    """
    return read(storage, "_storage", "torchrl", "storage_tensordict")


def collector_worker_processes(collector: Any) -> list:
    """The worker processes (``multiprocessing.Process``, in worker order) of a process
    collector: the ``MultiSyncCollector`` / ``MultiAsyncCollector`` that
    ``Collector(backend="process")`` builds.

    Wraps their undocumented ``procs`` attribute (torchrl 0.14.1), set when the workers start
    at construction. On an upgrade that renames it: read the new attribute (the collector's
    ``stats()`` counts the live workers but names none).

    Examples:
        >>> collector_worker_processes(object())  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        AttributeError: object has no 'procs' in torchrl ...
    """
    return read(collector, "procs", "torchrl", "collector_worker_processes")


def ray_remote_collectors(collector: Any) -> list:
    """The Ray actor handles of a ``RayCollector``'s per-actor collectors (each answers the
    ``Collector`` methods through ``.remote()``).

    Wraps ``RayCollector.remote_collectors`` (torchrl 0.14.1), a property outside the common
    collector API (``BaseCollector``). On an upgrade that renames it: read the new one.

    Examples:
        >>> from torchrl.collectors.distributed import RayCollector
        >>> isinstance(RayCollector.remote_collectors, property)
        True
    """
    return read(collector, "remote_collectors", "torchrl", "ray_remote_collectors")


def wrapped_env(env: Any) -> Any:
    """The library env a TorchRL wrapper holds (a ``GymEnv`` / ``GymWrapper``'s gymnasium env,
    with its gymnasium wrappers); None for an env that wraps none (a ``TransformedEnv``, a
    native ``EnvBase``).

    Wraps ``_EnvWrapper._env`` (torchrl 0.14.1), read from the instance's own attributes: the
    wrapper's ``__getattr__`` forwards unknown names to the wrapped env, so asking the wrapper
    could not tell an env that wraps none. On an upgrade that renames it: read the new one.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = GymEnv("Pendulum-v1")
        >>> wrapped_env(env).metadata["render_fps"], wrapped_env(TransformedEnv(env))
        (30, None)
    """
    return vars(env).get("_env") if hasattr(env, "__dict__") else None
