"""Private helpers: the allocator setting, the compile fallback, and every private API of
torch, torchrl and gymnasium the package uses (:mod:`torchrl_upms._utils.compat`)."""
