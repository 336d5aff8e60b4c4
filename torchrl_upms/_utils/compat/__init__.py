"""Every private or undocumented API of torch, torchrl, gymnasium and ray the package reads.

A release of torch, torchrl or gymnasium may rename or drop what is outside its documented API
without notice. Each such read lives here, in a function of its own, one module per library
(:mod:`.torch_api`, :mod:`.torchrl_api`, :mod:`.gymnasium_api`, :mod:`.ray_api`,
:mod:`.metadrive_api`, :mod:`.argparse_api`; :func:`.read.read` is the one ``getattr`` that
names the version and the function to update when a name is gone), and nowhere else in the
package
(``tests/test_compat.py`` scans the package's source for one outside this package, and tests
each function against the real object, so that the upgrade that breaks one fails its test).
Every function is re-exported here: callers import ``from torchrl_upms._utils.compat``.
Written for torch 2.13, torchrl 0.14.1, tensordict 0.14.3, gymnasium 1.x, ray 2.x and metadrive
0.4.3. On an upgrade that breaks one: find what the new version calls it (or a public API that
now does the same) and change that function alone; its callers stay as they are.

Where a public API does the same, the package uses it instead (e.g. the sampler reset of
:class:`~torchrl_upms.trainers.aggregation.AggregatedDataset` loads a fresh sampler's
``state_dict()``, it names none of the sampler's private keys). Not here either, being
TorchRL's public conventions: the ``"_reset"`` mask key, and the hooks a subclass defines
(``EnvBase._step`` / ``_reset`` / ``_set_seed``, ``Transform._call`` / ``_reset`` /
``_apply_transform``, ``LossModule._forward_value_estimator_keys``, ``Logger._create_experiment``).

Examples:
    >>> from torch import nn
    >>> [is_dropout(m) for m in nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.1))]
    [False, True]
"""

from __future__ import annotations

from torchrl_upms._utils.compat.argparse_api import parser_actions, parser_defaults
from torchrl_upms._utils.compat.gymnasium_api import (
    car_racing_hull,
    car_racing_tiles_visited,
    car_racing_track,
)
from torchrl_upms._utils.compat.metadrive_api import (
    metadrive_asset_pull_skipped,
    metadrive_assets_present,
    metadrive_protocol_env_class,
)
from torchrl_upms._utils.compat.ray_api import ray_temp_dir_options
from torchrl_upms._utils.compat.read import WRITTEN_FOR, installed_version, read
from torchrl_upms._utils.compat.torch_api import is_batch_or_instance_norm, is_dropout
from torchrl_upms._utils.compat.torchrl_api import (
    collector_worker_processes,
    ray_remote_collectors,
    storage_tensordict,
    wrapped_env,
)

__all__ = [
    "WRITTEN_FOR",
    "car_racing_hull",
    "car_racing_tiles_visited",
    "car_racing_track",
    "collector_worker_processes",
    "installed_version",
    "is_batch_or_instance_norm",
    "is_dropout",
    "metadrive_asset_pull_skipped",
    "metadrive_assets_present",
    "metadrive_protocol_env_class",
    "parser_actions",
    "parser_defaults",
    "ray_remote_collectors",
    "ray_temp_dir_options",
    "read",
    "storage_tensordict",
    "wrapped_env",
]
