"""The keys of the human teachers (a person at an input device, or a simulated one).

Examples:
    >>> HUMAN_ACTION
    ('teacher', 'human', 'action')
"""

from __future__ import annotations

from tensordict import NestedKey

# The action the (simulated) human would give on this row, [*B, A]: its action step reads it.
HUMAN_ACTION: NestedKey = ("teacher", "human", "action")
# Where the (simulated) human wants control on this row, bool [*B, 1] (its gate() reads it).
HUMAN_GATE: NestedKey = ("teacher", "human", "gate")
# The row a person drives in a batched env, bool [*B, 1] (HumanTeacher with env_index).
HUMAN_ROW: NestedKey = ("teacher", "human", "row")
# A simulated human's carried state (declared by SimulatedHuman.make_tensordict_primer()).
GATE_HISTORY: NestedKey = ("teacher", "human", "gate_history")  # bool [*B, D]: oldest first
ACTION_HISTORY: NestedKey = ("teacher", "human", "action_history")  # [*B, D, A]
LAPSE_LEFT: NestedKey = ("teacher", "human", "lapse_left")  # int64 [*B, 1]: steps of lapse left
