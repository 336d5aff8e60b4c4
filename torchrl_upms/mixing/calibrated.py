"""CalibratedRationalMixPolicy: UPMS with ``k`` and ``eps`` from the learner's own uncertainty.

The library's extension (the paper's defaults stay in
:class:`~torchrl_upms.mixing.upms.RationalMixPolicy`): an
:class:`~torchrl_upms.mixing.calibration.UncertaintyCalibration` refitted after every episode
sets ``k`` and ``eps``, and the impossibility rule calls the teacher in where the learner is
unsure, before the teacher's gate fires. With ``graded=True`` an absent teacher's ``U_T`` is
not ``inf`` but falls with its distance to the gate
(:func:`~torchrl_upms.modules.teachers.graded_uncertainty`, scaled by the calibrated ``u_half``), so
the two-sided rule weighs a drifting robot against the learner's confidence.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.mixing.base import Decision
from torchrl_upms.mixing.calibration import UncertaintyCalibration
from torchrl_upms.mixing.query import TeacherQuery
from torchrl_upms.mixing.upms import RationalMixPolicy
from torchrl_upms.modules.teachers import graded_uncertainty, has_gate_ratio


class CalibratedRationalMixPolicy(RationalMixPolicy):
    """:class:`RationalMixPolicy` whose ``k`` and ``eps`` follow the calibration.

    Args:
        teacher, learner: as in :class:`RationalMixPolicy`; with ``graded`` the teacher must
            have ``gate_ratio(tensordict)`` (:class:`~torchrl_upms.modules.teachers.GatedTeacher`
            with a ``ratio``).
        quantile: the calibration's ``q`` (the knob: the share of learner-driven states the
            learner keeps without calling the teacher).
        graded: a graded teacher uncertainty instead of ``inf`` while it is absent.
        calibration_seed: the calibration's MC draws (default: ``torch.initial_seed()``).
        **kwargs: passed to :class:`RationalMixPolicy` (``k`` and ``eps`` are the values
            before the first calibration).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.envs.pendulum import make_pendulum_teacher
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> policy = CalibratedRationalMixPolicy(
        ...     make_pendulum_teacher(), make_state_learner(3, action_dim=1), graded=True)
        >>> td = policy(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        >>> bool(torch.isfinite(td["teacher", "uncertainty"]).all())  # graded: never inf here
        True
    """

    def __init__(
        self,
        teacher,
        learner,
        *,
        quantile: float = 0.9,
        graded: bool = False,
        calibration_seed: int | None = None,
        **kwargs,
    ) -> None:
        super().__init__(teacher, learner, **kwargs)
        if graded and not has_gate_ratio(teacher):
            raise ValueError(
                f"graded=True needs a teacher with gate_ratio(tensordict) (how far toward its "
                f"gate, 1 at the gate); {type(teacher).__name__} has none: give GatedTeacher a "
                "ratio=."
            )
        seed = torch.initial_seed() % 2**31 if calibration_seed is None else calibration_seed
        self.calibration = UncertaintyCalibration(learner, quantile=quantile, seed=seed)
        self.graded = bool(graded)

    def decide(
        self, tensordict: TensorDictBase, u_t: torch.Tensor, u_l: torch.Tensor, query: TeacherQuery
    ) -> Decision:
        self.k, self.eps = float(self.calibration.k), float(self.calibration.eps)
        if self.graded:
            ratio = self.teacher.gate_ratio(tensordict).reshape(u_t.shape)
            graded = graded_uncertainty(ratio, float(self.calibration.u_half))
            u_t = torch.where(torch.isinf(u_t), graded, u_t)
            tensordict.set(keys.TEACHER_UNCERTAINTY, u_t)
        return super().decide(tensordict, u_t, u_l, query)
