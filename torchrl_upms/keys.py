"""The library's contract keys, defined once.

These are the keys the core (mixing policies, label rules, metrics, trainer) reads or writes.
All tensors are float32 ``[*batch, 1]`` unless said otherwise. An env's own keys (a lane
pose, a robot pose, a track) live in that env's module, so a new env edits no core file.

Examples:
    >>> from torchrl_upms import keys
    >>> keys.TEACHER_UNCERTAINTY
    ('teacher', 'uncertainty')
"""

from __future__ import annotations

from tensordict import NestedKey

# TorchRL's standard env keys.
OBSERVATION: NestedKey = "observation"
PIXELS: NestedKey = "pixels"  # uint8 [*batch, H, W, 3] (TorchRL's image layout)
ACTION: NestedKey = "action"
REWARD: NestedKey = "reward"
DONE: NestedKey = "done"
TERMINATED: NestedKey = "terminated"
TRUNCATED: NestedKey = "truncated"

# Safety signals an env may write on every step (bool; their metrics are None without them).
PENALTY: NestedKey = "penalty"
OUT_OF_BOUNDS: NestedKey = "out_of_bounds"
# A simulator's own safety record of the step (MetaDrive's step info, torchrl_upms.envs.metadrive):
# an env writing SAFETY_COST also writes OUT_OF_BOUNDS = cost > 0, the violation the trainer counts.
SAFETY_COST: NestedKey = ("safety", "cost")  # float: the native cost (0 or 1 on MetaDrive)
CRASH_VEHICLE: NestedKey = ("safety", "crash_vehicle")  # bool: hit a vehicle
CRASH_OBJECT: NestedKey = ("safety", "crash_object")  # bool: hit an object (cone, barrier...)
OUT_OF_ROAD: NestedKey = ("safety", "out_of_road")  # bool: off the road (ends the episode)
# bool: the episode ends well on this step (MetaDrive: arrived; LunarLander: landed, at rest;
# CartPole: balanced to the time limit); success rates count it on the episodes' last steps
SUCCESS: NestedKey = ("safety", "success")
ROUTE_COMPLETION: NestedKey = ("safety", "route_completion")  # float: share of the route driven

# Teacher side.
TEACHER_ACTION: NestedKey = ("teacher", "action")  # zeros where the teacher gave none
TEACHER_UNCERTAINTY: NestedKey = ("teacher", "uncertainty")  # >= 0, inf = not attending
TEACHER_QUERIED: NestedKey = ("teacher", "queried")  # bool: its action was asked for
TEACHER_IN_CONTROL: NestedKey = ("teacher", "in_control")  # bool state: it holds control

# Learner side.
LEARNER_ACTION: NestedKey = ("learner", "action")  # mean prediction
LEARNER_UNCERTAINTY: NestedKey = ("learner", "uncertainty")  # >= 0
LEARNER_VARIANCE: NestedKey = ("learner", "variance")  # [*batch, action_dim]
LEARNER_PROBS: NestedKey = ("learner", "probs")  # [*batch, n]: a categorical learner's mean

# Explorer side (never stored in the rollout, only passed between modules).
EXPLORER_ACTION: NestedKey = ("explorer", "action")

# Mixing policy.
MIX_ALPHA_TEACHER: NestedKey = ("mix", "alpha_teacher")
MIX_ALPHA_LEARNER: NestedKey = ("mix", "alpha_learner")
MIX_P_TEACHER: NestedKey = ("mix", "p_teacher")
MIX_SOURCE: NestedKey = ("mix", "source")  # int64: 0 teacher, 1 learner, 2 explorer
MIX_IMPOSSIBLE: NestedKey = ("mix", "impossible")  # bool
# bool: a teacher label the rule keeps for its own model, out of the learner's dataset
MIX_HELD_OUT: NestedKey = ("mix", "held_out")

# The conformal rule's online calibration (torchrl_upms.mixing.quantile_tracking), [*B, 1] each.
CONFORMAL_Q: NestedKey = ("conformal", "q")  # the quantile in force at the step
CONFORMAL_UNCERTAINTY: NestedKey = ("conformal", "uncertainty")  # the calibrated U_L weighed
CONFORMAL_MISS: NestedKey = ("conformal", "miss")  # bool: labelled, outside the interval
CONFORMAL_WEIGHT: NestedKey = ("conformal", "weight")  # Omega / p: 0 where not labelled
CONFORMAL_UPDATE: NestedKey = ("conformal", "update")  # the row's share of q's update
CONFORMAL_AUDIT: NestedKey = ("conformal", "audit")  # bool: an audit label of a learner's step

# Rows of the aggregated dataset (besides the observation keys).
LABEL: NestedKey = "label"  # the action to imitate
LABEL_SOURCE: NestedKey = "label_source"  # int64: 0 teacher label, 1 self-label
EPISODE: NestedKey = "episode"  # int64: the episode the row was collected in

# The episode record's bookkeeping (torchrl_upms.record.episodes), int64 [*B, 1] each.
RECORD_ENV: NestedKey = ("record", "env")  # the env's row in the batch (across workers)
RECORD_STEP: NestedKey = ("record", "step")  # the step in the protocol episode, 0..horizon-1
RECORD_EPISODE: NestedKey = ("record", "episode")  # the protocol episode
RECORD_LEARNER_VERSION: NestedKey = ("record", "learner_version")  # acting weights' fit; -1
RECORD_AGGREGATED: NestedKey = ("record", "aggregated")  # bool: the row got a label

# Fleet teaching (torchrl_upms.fleet): M teachers attend N robots, [*B, 1] each, written by the
# allocation on every step and carried to the next one by its primer.
FLEET_TEACHER: NestedKey = ("fleet", "teacher")  # int64: who attends the robot this step, -1 none
FLEET_ATTENDED: NestedKey = ("fleet", "attended")  # int64: its teacher's steps on it, this one in
FLEET_RESET_LEFT: NestedKey = ("fleet", "reset_left")  # int64: reset steps owed after this one
FLEET_IDLE: NestedKey = ("fleet", "idle")  # bool: the robot waits for its hard reset (a no-op)
FLEET_RESET_DONE: NestedKey = ("fleet", "reset_done")  # bool: its hard reset ends on this step
FLEET_PRIORITY: NestedKey = ("fleet", "priority")  # float: its priority, -inf: wants no teacher

# Values of MIX_SOURCE (and of LABEL_SOURCE: 0 and 1).
SOURCE_TEACHER = 0
SOURCE_LEARNER = 1
SOURCE_EXPLORER = 2


def next_key(key: NestedKey) -> tuple[str, ...]:
    """Returns ``key`` under ``"next"``.

    Examples:
        >>> next_key(("teacher", "in_control"))
        ('next', 'teacher', 'in_control')
    """
    return ("next",) + ((key,) if isinstance(key, str) else tuple(key))
