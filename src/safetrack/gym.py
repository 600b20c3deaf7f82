"""A Gymnasium environment in which a certified safety layer shields a learning agent.

``import safetrack.gym`` registers ``safetrack/Navigation-v0``. The agent proposes a target
point in the plane (the action in [-1, 1]² scaled by ``action_range``: an offset of up to
``action_range`` metres along each axis from the robot's position); the shield (``method``:
the moving governor by default, ``pbf`` the paper's governor) makes it safe — the agent's
point becomes the end of the path the layer follows, and the layer moves towards it only as
far as its certificate allows (the local safe zone (14) for ``pbf``, a certified stopping
trajectory for the moving governor). Safety therefore does not depend on the policy: a random
agent never collides. The robot has the audit's limits (2 m/s, 4 m/s²).

Each episode is a world generated from the episode's seed (``kind``: circles, polygons or
maze, as the audit's), sensed by the lidar; ``action_repeat`` control periods (0.1 s by
default) pass per agent step; the registered spec ends an episode after 600 agent steps (60 s).
Spaces, in metres: the action in [-1, 1]² times ``action_range`` [m] is the target's offset from
the robot; the observation's ``scan`` holds the ranges [m] of ``n_beams`` beams over 360°
(no return or invalid: β, the sensing range), ``state`` the robot's state x ([x, ẋ, y, ẏ, θ,
θ̇] in m, m/s, rad, rad/s) and ``goal`` the goal relative to the robot [m]. Reward: progress
towards the goal [m].
``info``: ``collision`` (true clearance < 0 in that step), ``delta_e`` (least ΔE — for the
moving governor its chain slack — in that step),
``decision`` (the shield's: tracking / holding), ``g_bar`` and ``true_clearance``.
"""

from __future__ import annotations

import copy
import math
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from safetrack.campaigns.audit import AUDIT_TEMPLATE
from safetrack.config import build, build_plant, parse_scenario
from safetrack.governor import Status
from safetrack.safety import DEFAULT_LAYER
from safetrack.simulator import LoopRun, Observation, Outcome
from safetrack.world.generate import GOAL, KINDS, START, generate

ENV_ID = "safetrack/Navigation-v0"
#: ``info["decision"]`` of each status code.
_DECISIONS = {int(status): status.name.lower() for status in Status}


class NavigationEnv(gymnasium.Env):
    """Shielded navigation to a goal through a generated unknown world (see module doc)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        kind: str = "circles",
        action_range: float = 5.0,
        action_repeat: int = 10,
        t_max: float = 60.0,
        n_beams: int = 90,
        method: str = DEFAULT_LAYER,
        compiled_periods: bool = True,
    ) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind: must be one of {', '.join(KINDS)} (got {kind!r})")
        if not action_range > 0 or action_repeat < 1 or not t_max > 0 or n_beams < 4:
            raise ValueError("action_range, t_max > 0, action_repeat >= 1, n_beams >= 4")
        self.kind = kind
        self.action_repeat = int(action_repeat)
        #: An agent step's periods in one compiled call where the run is its case
        #: (safetrack.compiled_loop); False steps them one at a time (the same record).
        self.compiled_periods = bool(compiled_periods)
        template = copy.deepcopy(AUDIT_TEMPLATE)
        template["planner"] = {"type": "fixed"}
        template.pop("mapping")
        template["path"] = [[START[0], START[1], 0.0], [GOAL[0], GOAL[1], 0.0]]
        template["goal"] = [GOAL[0], GOAL[1], 0.0]
        template["sensing"] = {**template["sensing"], "n_beams": int(n_beams)}
        template["simulation"] = {**template["simulation"], "t_max": float(t_max)}
        template["safety"] = {"method": method}
        self._scenario = parse_scenario(template, "NavigationEnv")
        self._beta = float(self._scenario.sensing.sensing_range)
        n_states = build_plant(self._scenario.robot).model.n_states
        self.action_range = float(action_range)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "scan": spaces.Box(0.0, self._beta, (int(n_beams),), dtype=np.float32),
                "state": spaces.Box(-np.inf, np.inf, (n_states,), dtype=np.float32),
                "goal": spaces.Box(-np.inf, np.inf, (2,), dtype=np.float32),
            }
        )
        # (the action space's bounds as float64: what np.clip took them as)
        self._low = self.action_space.low.astype(float)
        self._high = self.action_space.high.astype(float)
        self._run: LoopRun | None = None
        self._observation: Observation | None = None

    def _obs(self, observation: Observation) -> dict[str, np.ndarray]:
        ranges = observation.scan.ranges if observation.scan is not None else np.zeros(0)
        # (np.minimum of np.maximum: np.clip's values, in a third of its time on 90 beams)
        clipped = np.minimum(np.maximum(ranges, 0.0), self._beta)
        scan = np.where(np.isfinite(ranges), clipped, self._beta)
        return {
            "scan": scan.astype(np.float32),
            "state": observation.x.astype(np.float32),
            "goal": (observation.goal[:2] - observation.y[:2]).astype(np.float32),
        }

    def target_of(self, action: np.ndarray) -> np.ndarray:
        """The point an action proposes: the robot's position plus ``action_range`` × the
        action, clipped to [-1, 1]² (so up to ``action_range`` metres along each axis)."""
        if self._observation is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=float).reshape(-1)
        if action.shape != (2,) or not (math.isfinite(action[0]) and math.isfinite(action[1])):
            raise ValueError(f"action: must be 2 finite numbers in [-1, 1] (got {action.tolist()})")
        unit = np.minimum(np.maximum(action, self._low), self._high)
        return self._observation.y[:2] + self.action_range * unit

    def _distance_to_goal(self, observation: Observation) -> float:
        return float(np.linalg.norm(observation.goal[:2] - observation.y[:2]))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        world = generate(self.kind, self.np_random).world
        loop, x0 = build(self._scenario, world)
        self._run = loop.begin(x0)
        self._run.compiled_periods = self.compiled_periods
        self._observation = self._run.reset(seed=int(self.np_random.integers(2**31)))
        return self._obs(self._observation), {"world": self.kind}

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._run is None or self._observation is None:
            raise RuntimeError("call reset() before step()")
        before = self._distance_to_goal(self._observation)
        target = self.target_of(action)
        # The action_repeat periods in one compiled call when the run is its case
        # (safetrack.compiled_loop), else one step at a time: the same record either way.
        out = self._run.step_toward(target, self.action_repeat)
        status, g_bar = out.status, out.g_bar
        delta_e, clearance = out.min_delta_e, out.min_true_clearance
        collision = clearance < 0
        self._observation = last = out.observation
        result_done = self._run.done
        reached = result_done and self._run.stop == Outcome.REACHED
        terminated = bool(reached or collision)
        truncated = bool(result_done and not terminated)
        reward = before - self._distance_to_goal(last)
        info = {
            "collision": bool(collision),
            "delta_e": delta_e,
            "decision": _DECISIONS[int(status)],
            "g_bar": np.asarray(g_bar, dtype=float).copy(),
            "true_clearance": clearance,
            "reached": bool(reached),
        }
        return self._obs(last), float(reward), terminated, truncated, info


#: The registered episode limit: the default 60 s of simulated time at 10 control periods of
#: 0.01 s per agent step (the environment also ends an episode at its own ``t_max``).
MAX_EPISODE_STEPS = 600

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="safetrack.gym:NavigationEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
