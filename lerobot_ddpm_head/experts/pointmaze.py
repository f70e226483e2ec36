"""PointMaze expert: descend a BFS distance field over maze cells, breaking ties at random.

Ties are drawn once per cell and episode, so on the ring (two equally short routes) an episode commits
to one side and the demonstrations go both ways. Waypoints are cell centres, the last one the goal;
control is PD: ``clip(kp (wp - pos) - kd vel, -1, 1)``.
"""

from __future__ import annotations

import numpy as np

from lerobot_ddpm_head.envs.mazes import bfs_distances
from lerobot_ddpm_head.experts.base import Expert, NamedObs


class PointMazeExpert(Expert):
    name = "bfs"

    def __init__(self, kp: float = 10.0, kd: float = 1.0):
        self.kp, self.kd = kp, kd

    def reset(self, env, obs, rng):
        self.maze = env.unwrapped.maze
        self.grid = [[1 if v == 1 else 0 for v in row] for row in self.maze.maze_map]
        self.n = NamedObs(env.get_wrapper_attr("spec_"))
        self.rng = rng
        self.goal = self.n.vec(obs, "goal_x", "goal_y")
        self.goal_cell = tuple(int(v) for v in self.maze.cell_xy_to_rowcol(self.goal))
        self.dist = bfs_distances(self.grid, self.goal_cell)
        self.choice: dict[tuple[int, int], tuple[int, int]] = {}
        self.route: list[tuple[int, int]] = []

    def _next_cell(self, cell):
        if cell not in self.choice:
            d = self.dist.get(cell)
            r, c = cell
            nbrs = [(r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))]
            best = [nb for nb in nbrs if d is not None and self.dist.get(nb) == d - 1]
            self.choice[cell] = best[self.rng.integers(len(best))] if best else self.goal_cell
        return self.choice[cell]

    def act(self, obs):
        pos, vel = self.n.vec(obs, "x", "y"), self.n.vec(obs, "vx", "vy")
        cell = tuple(int(v) for v in self.maze.cell_xy_to_rowcol(pos))
        if not self.route or self.route[-1] != cell:
            self.route.append(cell)
        if cell == self.goal_cell or cell not in self.dist:
            wp = self.goal
        else:
            nxt = self._next_cell(cell)
            wp = self.goal if nxt == self.goal_cell else self.maze.cell_rowcol_to_xy(np.array(nxt))
        return np.clip(self.kp * (wp - pos) - self.kd * vel, -1.0, 1.0).astype(np.float32)

    def info(self):
        return {"route": [list(c) for c in self.route]}
