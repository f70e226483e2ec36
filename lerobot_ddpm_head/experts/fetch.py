"""Fetch experts: Reach, Push (two-sided approach paths) and PickAndPlace.

Actions are (dx, dy, dz, gripper) in [-1, 1]; the mocap moves 5 cm per unit, so ``k * error`` with
k = 10 closes half the gap each step. Gripper +1 opens, -1 closes.
"""

from __future__ import annotations

import numpy as np

from lerobot_ddpm_head.experts.base import Expert, NamedObs


def _move(target, grip, gripper: float, gain: float = 10.0) -> np.ndarray:
    a = np.zeros(4)
    a[:3] = np.clip(gain * (np.asarray(target) - grip), -1.0, 1.0)
    a[3] = gripper
    return a.astype(np.float32)


class FetchReachExpert(Expert):
    name = "reach"

    def reset(self, env, obs, rng):
        self.n = NamedObs(env.get_wrapper_attr("spec_"))

    def act(self, obs):
        return _move(self.n.xyz(obs, "goal"), self.n.xyz(obs, "grip"), 0.0)


class FetchPushExpert(Expert):
    """Approach a pre-push point behind the block, over it or around it on a random side, then push.

    Pre-push point: ``block - 0.06 d`` on the goal->block line (d = unit push direction). Route
    ``over``: rise, fly above the pre-push point, descend. Routes ``left``/``right``: stay low and pass
    beside the block on that side. The push aims the fingers just behind the block, corrects sideways
    drift, slows near the goal and holds still within 2.5 cm.
    """

    name = "push"
    ROUTES = ("over", "left", "right")

    def __init__(self, routes: tuple[str, ...] = ROUTES):
        bad = [r for r in routes if r not in self.ROUTES]
        if bad or not routes:
            raise ValueError(f"routes={routes!r}: choose from {self.ROUTES}.")
        self.routes = tuple(routes)

    def reset(self, env, obs, rng):
        self.n = NamedObs(env.get_wrapper_attr("spec_"))
        self.route = self.routes[rng.integers(len(self.routes))]
        self.first_route = self.route
        self.phase = "plan"
        self.waypoints: list[np.ndarray] = []

    def _plan(self, grip, block, goal):
        d = goal[:2] - block[:2]
        d = d / (np.linalg.norm(d) + 1e-9)
        perp = np.array([-d[1], d[0]])
        z_low, z_high = block[2], block[2] + 0.10
        pre = np.r_[block[:2] - 0.06 * d, z_low]
        if self.route == "over":
            wps = [np.r_[grip[:2], z_high], np.r_[pre[:2], z_high], pre]
        else:
            s = 1.0 if self.route == "left" else -1.0
            side = block[:2] + s * 0.08 * perp
            wps = [
                np.r_[grip[:2], z_low + 0.01],
                np.r_[side + 0.04 * d, z_low + 0.01],
                np.r_[side - 0.06 * d, z_low],
                pre,
            ]
        self.waypoints = wps
        self.phase = "approach"

    def act(self, obs):
        grip, block, goal = self.n.xyz(obs, "grip"), self.n.xyz(obs, "object"), self.n.xyz(obs, "goal")
        to_goal = goal[:2] - block[:2]
        dist = np.linalg.norm(to_goal)
        if dist < 0.025:
            self.phase = "hold"
        if self.phase == "hold":
            if dist > 0.04:  # knocked away: re-plan from where we are
                self.phase = "plan"
            else:
                return np.zeros(4, dtype=np.float32)
        if self.phase == "plan":
            self._plan(grip, block, goal)
        if self.phase == "approach":
            wp = self.waypoints[0]
            if np.linalg.norm(wp - grip) < 0.02:
                self.waypoints.pop(0)
                if not self.waypoints:
                    self.phase = "push"
            if self.phase == "approach":
                return _move(self.waypoints[0], grip, -1.0, gain=15.0)
        # push: keep the fingers on the goal->block line, just behind the block, and advance.
        d = to_goal / (dist + 1e-9)
        behind = block[:2] - 0.045 * d
        off_line = np.linalg.norm(grip[:2] - behind)
        if off_line > 0.07 or grip[2] > block[2] + 0.03:  # lost contact geometry: approach again
            self.phase = "plan"
            self.route = "over"
            return _move(np.r_[grip[:2], block[2] + 0.10], grip, -1.0)
        step = min(dist, 0.05)  # slows down near the goal
        target = np.r_[behind + step * d, block[2]]
        return _move(target, grip, -1.0, gain=10.0)

    def info(self):
        return {"route": self.first_route, "replanned": self.route != self.first_route}


class FetchPickAndPlaceExpert(Expert):
    """Above the block, gripper open -> descend -> close a few steps -> carry to the goal; restart on slip."""

    name = "pick_and_place"

    def reset(self, env, obs, rng):
        self.n = NamedObs(env.get_wrapper_attr("spec_"))
        self.phase, self.t = "above", 0

    def act(self, obs):
        grip, block, goal = self.n.xyz(obs, "grip"), self.n.xyz(obs, "object"), self.n.xyz(obs, "goal")
        above = block + np.array([0.0, 0.0, 0.06])
        if self.phase == "above":
            if np.linalg.norm(above - grip) < 0.015:
                self.phase = "descend"
            else:
                return _move(above, grip, 1.0)
        if self.phase == "descend":
            if np.linalg.norm(block - grip) < 0.008:
                self.phase, self.t = "close", 0
            else:
                return _move(block, grip, 1.0)
        if self.phase == "close":
            self.t += 1
            if self.t > 4:
                self.phase = "carry"
            return _move(block, grip, -1.0)
        # carry
        if np.linalg.norm(block - grip) > 0.03:  # slipped: start over
            self.phase = "above"
            return _move(np.r_[grip[:2], block[2] + 0.06], grip, 1.0)
        return _move(goal, grip, -1.0)
