"""RayBatchedEnv: one batched env of N robots whose simulations run in W Ray actors.

A fleet's robots are remote, its allocation central: the policy (learner, mixing rule, the
fleet's priority and allocation) runs in this process on the whole batch ``[N]`` every step,
and each of the W actors steps its own ``N / W`` robots (an env ``make_env(N / W)`` built in
the actor). A step sends each actor its rows' action and gathers the next observations, in
robot order, so every transform, primer and policy above sees one env of batch ``[N]``; the
trainer's ``"direct"`` backend runs it as it runs a local env.

Seeding: :meth:`set_seed` gives actor ``w`` the seed ``seed + w * N / W``. An env that seeds
its robots one by one from its seed (gymnasium's vector envs: robot ``i`` gets ``seed + i``,
as :func:`~torchrl_upms.envs.pendulum.make_pendulum_env` builds) then runs the same robots as
``make_env(N)`` seeded with ``seed`` in this process: a run over the actors gives the counts
of the local run at the same seed, bit for bit. An env that draws all its robots from one
generator (``LaneFollowingEnv``) runs other, equally seeded robots.

A dead actor (killed, its node lost) is an error naming it (:class:`RemoteRobotsDied`) at the
next step or reset, never a hang: the actors are asked with a timeout.

Examples:
    >>> import ray, functools
    >>> from torchrl_upms.collectors.local_ray import start_local_ray
    >>> from torchrl_upms.envs.pendulum import make_pendulum_base
    >>> _ = start_local_ray(2)
    >>> env = RayBatchedEnv(make_pendulum_base, num_envs=4, num_workers=2)
    >>> env.batch_size
    torch.Size([4])
    >>> env.rollout(3, break_when_any_done=False)["next", "reward"].shape
    torch.Size([4, 3, 1])
    >>> env.close(); ray.shutdown()
"""

from __future__ import annotations

import os
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from torchrl_upms.checks import check_callable, check_int, check_real


class RemoteRobotsDied(RuntimeError):
    """A Ray actor of a :class:`RayBatchedEnv` is dead (the message names it and its robots)."""


class _Robots:
    """The actor's side: an env of ``num_envs`` robots, stepped on request."""

    def __init__(self, make_env: Callable[[int], EnvBase], num_envs: int) -> None:
        torch.set_num_threads(1)
        self.env = make_env(num_envs)

    def pid(self) -> int:
        return os.getpid()

    def specs(self):
        return (
            self.env.full_observation_spec,
            self.env.full_action_spec,
            (self.env.full_reward_spec, self.env.full_done_spec),
        )

    def set_seed(self, seed: int) -> None:
        self.env.set_seed(seed)

    def reset(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        return self.env.reset(tensordict)

    def step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.env.step(tensordict).get("next")

    def close(self) -> None:
        self.env.close()


def _unbatched(spec):
    """The spec of one robot: ``spec`` indexed at robot 0."""
    return spec[0]


class RayBatchedEnv(EnvBase):
    """N robots stepped in lock-step by W Ray actors (module docstring).

    Args:
        make_env: a picklable callable, ``make_env(n)`` an env of batch ``[n]`` (a module-level
            function, or a ``functools.partial`` of one); built once in each actor.
        num_envs: N, the robots in all; a multiple of ``num_workers``.
        num_workers: W, the actors.
        remote_options: Ray's ``.options(...)`` for each actor (default: one CPU each).
        timeout: seconds to wait for an actor's answer before calling it dead.

    Raises:
        ImportError: ray is not installed (the ``ray`` extra).
        RuntimeError: no Ray cluster is running (``ray.init`` or
            :func:`~torchrl_upms.collectors.local_ray.start_local_ray` first).
    """

    def __init__(
        self,
        make_env: Callable[[int], EnvBase],
        num_envs: int,
        num_workers: int = 2,
        *,
        remote_options: dict | None = None,
        timeout: float = 120.0,
    ) -> None:
        check_callable("make_env", make_env)
        check_int("num_workers", num_workers, low=1)
        check_int("num_envs", num_envs, low=num_workers)
        if num_envs % num_workers:
            raise ValueError(
                f"num_envs={num_envs} does not split into num_workers={num_workers} equal parts."
            )
        self.timeout = check_real("timeout", timeout, low=0, low_open=True)
        try:
            import ray
        except ImportError as err:
            raise ImportError("RayBatchedEnv needs ray: install the ray extra.") from err
        if not ray.is_initialized():
            raise RuntimeError("RayBatchedEnv needs a running Ray cluster: call ray.init first.")
        self._ray = ray
        self.num_workers, self.per_worker = int(num_workers), num_envs // num_workers
        remote = ray.remote(_Robots).options(**(remote_options or {"num_cpus": 1}))
        self.actors = [remote.remote(make_env, self.per_worker) for _ in range(num_workers)]
        observation, action, (reward, done) = self._ask("building its env", "specs", [()])[0]
        if tuple(observation.shape) != (self.per_worker,):
            for actor in self.actors:  # none is left behind
                ray.kill(actor)
            raise ValueError(
                f"make_env({self.per_worker}) built an env of batch {tuple(observation.shape)}; "
                f"RayBatchedEnv needs batch ({self.per_worker},) (one row per robot)."
            )
        super().__init__(batch_size=torch.Size([num_envs]))
        shape = (num_envs,)
        self.full_observation_spec = _unbatched(observation).expand(*shape, *observation.shape[1:])
        self.full_action_spec = _unbatched(action).expand(*shape, *action.shape[1:])
        self.full_reward_spec = _unbatched(reward).expand(*shape, *reward.shape[1:])
        self.full_done_spec = _unbatched(done).expand(*shape, *done.shape[1:])

    # ------------------------------------------------------------------ remote calls
    def _ask(self, what: str, method: str, args: list[tuple], actors=None) -> list:
        """``method(*args[w])`` on every actor (one tuple for all, or one per actor)."""
        actors = self.actors if actors is None else actors
        args = args * len(actors) if len(args) == 1 else args
        futures = [getattr(a, method).remote(*x) for a, x in zip(actors, args, strict=True)]
        try:
            return self._ray.get(futures, timeout=self.timeout)
        except (self._ray.exceptions.RayActorError, self._ray.exceptions.GetTimeoutError) as err:
            dead = self._dead(futures)
            raise RemoteRobotsDied(f"{dead} while {what} ({type(err).__name__})") from err

    def _dead(self, futures) -> str:
        names = []
        for w, future in enumerate(futures):
            try:
                self._ray.get(future, timeout=0.1)
            except Exception:  # noqa: BLE001 - any failure of that actor names it
                first = w * self.per_worker
                names.append(f"Ray actor {w} (robots {first}-{first + self.per_worker - 1})")
        return ", ".join(names) or "a Ray actor"

    def worker_pids(self) -> list[int]:
        """The actors' process ids (one per actor, in robot order)."""
        return self._ask("asking its pid", "pid", [()])

    # ------------------------------------------------------------------ EnvBase
    def _parts(self, tensordict: TensorDictBase | None) -> list:
        if tensordict is None:
            return [(None,)] * self.num_workers
        return [(part,) for part in tensordict.split(self.per_worker, 0)]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None:
            keep = [k for k in ("_reset",) if k in tensordict.keys()]
            tensordict = tensordict.select(*keep) if keep else None
        parts = self._ask("resetting", "reset", self._parts(tensordict))
        return torch.cat(parts, 0)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.select(*self.action_keys)
        return torch.cat(self._ask("stepping", "step", self._parts(actions)), 0)

    def _set_seed(self, seed: int | None) -> None:
        base = 0 if seed is None else int(seed)
        seeds = [(base + w * self.per_worker,) for w in range(self.num_workers)]
        self._ask("seeding", "set_seed", seeds)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Closes the actors' envs and ends the actors (a dead actor is skipped)."""
        for actor in getattr(self, "actors", []):
            try:
                self._ray.get(actor.close.remote(), timeout=10)
            except Exception:  # noqa: BLE001 - closing what is left; a dead one is gone
                pass
            self._ray.kill(actor)
        self.actors = []
        super().close(raise_if_closed=False)
