"""trifinger_mj: CausalWorld's TriFinger pushing tasks on MuJoCo, for transfer and curriculum studies."""

import os

# Offscreen rendering without a display: EGL works on CPU-only machines through Mesa. MuJoCo reads this
# when it first creates a GL context, so it must be set before a Renderer exists; a user's choice wins.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register  # noqa: E402

__version__ = "0.1.0"

_ENTRY = "trifinger_mj.env:TriFingerEnv"

# CausalWorld's pushing task as it ships (0.065 m cube, fixed goal), with the paper's Eqn 2 reward.
register(id="TriFingerPush-v0", entry_point=_ENTRY)
# The paper's tasks (Table 1): the preliminary task and the advanced stage of tasks 1-3, and the grasp
# pre-training task (Eqn 3). Their ranges are in assets/spaces.yaml.
_PAPER = {"intervention_space": "paper"}
register(id="TriFingerPushFixed-v0", entry_point=_ENTRY, kwargs={**_PAPER, "distribution": "paper_fixed"})
register(id="TriFingerPushSize-v0", entry_point=_ENTRY, kwargs={**_PAPER, "distribution": "size_advanced"})
register(id="TriFingerPushGoal-v0", entry_point=_ENTRY, kwargs={**_PAPER, "distribution": "goal_advanced"})
register(id="TriFingerPushMass-v0", entry_point=_ENTRY, kwargs={**_PAPER, "distribution": "mass_advanced"})
register(id="TriFingerGrasp-v0", entry_point=_ENTRY, kwargs={**_PAPER, "distribution": "paper_fixed", "task": "grasp"})
