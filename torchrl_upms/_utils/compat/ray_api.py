"""ray's private ``ray.init`` keyword for the session directory (written for ray 2.x).

Examples:
    >>> sorted(ray_temp_dir_options("/tmp/ray-x"))
    ['_temp_dir']
"""

from __future__ import annotations


def ray_temp_dir_options(temp_dir: str | None) -> dict:
    """The ``ray.init`` keyword that puts Ray's session directory at ``temp_dir`` (none for
    None: Ray's default).

    Wraps ``ray.init``'s private ``_temp_dir`` argument (ray 2.x). On an upgrade that renames
    it: return the new keyword.

    Examples:
        >>> ray_temp_dir_options("/tmp/ray-test"), ray_temp_dir_options(None)
        ({'_temp_dir': '/tmp/ray-test'}, {})
    """
    return {"_temp_dir": temp_dir} if temp_dir is not None else {}
