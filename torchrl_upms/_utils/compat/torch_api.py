"""torch's private dropout and norm bases (written for torch 2.13).

Examples:
    >>> from torch import nn
    >>> is_dropout(nn.Dropout(0.1)), is_batch_or_instance_norm(nn.BatchNorm1d(2))
    (True, True)
"""

from __future__ import annotations

from typing import Any

from torchrl_upms._utils.compat.read import read


def is_dropout(module: Any) -> bool:
    """True if ``module`` is one of torch's dropout layers (any ``p``): ``nn.Dropout``,
    ``Dropout1d/2d/3d``, ``AlphaDropout``, ``FeatureAlphaDropout``, or a subclass.

    Wraps torch's private common base ``torch.nn.modules.dropout._DropoutNd`` (torch 2.13), so
    that a dropout class torch adds is recognised too. On an upgrade that renames it: use the
    new base, or the tuple of torch's public dropout classes.

    Examples:
        >>> from torch import nn
        >>> is_dropout(nn.Dropout2d(0.2)), is_dropout(nn.Linear(2, 2))
        (True, False)
    """
    from torch.nn.modules import dropout

    return isinstance(module, read(dropout, "_DropoutNd", "torch", "is_dropout"))


def is_batch_or_instance_norm(module: Any) -> bool:
    """True if ``module`` is one of torch's batch or instance norms (``BatchNorm1d/2d/3d``,
    ``SyncBatchNorm``, ``InstanceNorm1d/2d/3d`` and their lazy forms): the norms whose
    statistics span the batch or running averages (not ``LayerNorm`` or ``GroupNorm``).

    Wraps torch's private common base ``torch.nn.modules.batchnorm._NormBase`` (torch 2.13).
    On an upgrade that renames it: use the new base, or the tuple of the public classes above.

    Examples:
        >>> from torch import nn
        >>> is_batch_or_instance_norm(nn.BatchNorm1d(4)), is_batch_or_instance_norm(nn.LayerNorm(4))
        (True, False)
    """
    from torch.nn.modules import batchnorm

    return isinstance(module, read(batchnorm, "_NormBase", "torch", "is_batch_or_instance_norm"))
