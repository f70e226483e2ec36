"""Named PointMaze layouts and maze-map validation (pure Python, no mujoco).

A maze map is a list of rows, ``1`` = wall, ``0`` = free; cells are ``(row, col)``. Built-in
gymnasium-robotics mazes keep their upstream random start/goal cells; our named layouts fix them.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from lerobot_ddpm_head.envs.specs import POINTMAZE_BUILTIN


@dataclass(frozen=True)
class MazeLayout:
    maze_map: tuple[tuple[int, ...], ...]
    start_cell: tuple[int, int] | None  # None: upstream random start
    goal_cell: tuple[int, int] | None  # None: upstream random goal
    description: str = ""


# The ring around a one-cell pillar: from (1,2) to (3,2) there are two equally short routes (left and
# right of the pillar). A BFS expert with random tie-breaks demonstrates both; a policy that averages
# them drives straight into the pillar.
RING = MazeLayout(
    maze_map=((1, 1, 1, 1, 1), (1, 0, 0, 0, 1), (1, 0, 1, 0, 1), (1, 0, 0, 0, 1), (1, 1, 1, 1, 1)),
    start_cell=(1, 2),
    goal_cell=(3, 2),
    description="5x5 ring around a pillar; two equally short routes (bimodal demonstrations)",
)

# Upstream maps (gymnasium_robotics/envs/maze/maps.py), copied so that the expert can plan without
# importing gymnasium_robotics. "r"/"g"/"c" markers are free cells.
_U_MAZE = ((1, 1, 1, 1, 1), (1, 0, 0, 0, 1), (1, 1, 1, 0, 1), (1, 0, 0, 0, 1), (1, 1, 1, 1, 1))
_OPEN = (
    (1, 1, 1, 1, 1, 1, 1),
    (1, 0, 0, 0, 0, 0, 1),
    (1, 0, 0, 0, 0, 0, 1),
    (1, 0, 0, 0, 0, 0, 1),
    (1, 1, 1, 1, 1, 1, 1),
)
_MEDIUM = (
    (1, 1, 1, 1, 1, 1, 1, 1),
    (1, 0, 0, 1, 1, 0, 0, 1),
    (1, 0, 0, 1, 0, 0, 0, 1),
    (1, 1, 0, 0, 0, 1, 1, 1),
    (1, 0, 0, 1, 0, 0, 0, 1),
    (1, 0, 1, 0, 0, 1, 0, 1),
    (1, 0, 0, 0, 1, 0, 0, 1),
    (1, 1, 1, 1, 1, 1, 1, 1),
)
_LARGE = (
    (1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1),
    (1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1),
    (1, 0, 1, 1, 0, 1, 0, 1, 0, 1, 0, 1),
    (1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1),
    (1, 0, 1, 1, 1, 1, 0, 1, 1, 1, 0, 1),
    (1, 0, 0, 1, 0, 1, 0, 0, 0, 0, 0, 1),
    (1, 1, 0, 1, 0, 1, 0, 1, 0, 1, 1, 1),
    (1, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1),
    (1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1),
)

LAYOUTS: dict[str, MazeLayout] = {
    "PointMaze_UMaze-v3": MazeLayout(_U_MAZE, None, None, "upstream U-maze"),
    "PointMaze_Open-v3": MazeLayout(_OPEN, None, None, "upstream open arena"),
    "PointMaze_Medium-v3": MazeLayout(_MEDIUM, None, None, "upstream medium maze"),
    "PointMaze_Large-v3": MazeLayout(_LARGE, None, None, "upstream large maze"),
    "PointMaze_Ring-v3": RING,
}
CUSTOM_TASK = "PointMaze_Custom-v3"  # any layout given in the config as maze_map/start_cell/goal_cell
POINTMAZE_TASKS = tuple(LAYOUTS) + (CUSTOM_TASK,)
assert set(POINTMAZE_BUILTIN) <= set(LAYOUTS)


def free_cells(maze_map) -> list[tuple[int, int]]:
    return [(r, c) for r, row in enumerate(maze_map) for c, v in enumerate(row) if v == 0]


def bfs_distances(maze_map, goal_cell) -> dict[tuple[int, int], int]:
    """Number of 4-connected moves from every free cell to ``goal_cell`` (unreachable cells absent)."""
    goal = tuple(goal_cell)
    dist = {goal: 0}
    queue = deque([goal])
    n_rows, n_cols = len(maze_map), len(maze_map[0])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < n_rows and 0 <= nc < n_cols and maze_map[nr][nc] == 0 and (nr, nc) not in dist:
                dist[(nr, nc)] = dist[(r, c)] + 1
                queue.append((nr, nc))
    return dist


def _check_cell(name: str, cell, maze_map) -> tuple[int, int]:
    if cell is None:
        return None
    if len(cell) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in cell):
        raise ValueError(f"{name}={cell!r} is not a cell: give [row, col] as two integers.")
    r, c = cell
    if not (0 <= r < len(maze_map) and 0 <= c < len(maze_map[0])):
        raise ValueError(
            f"{name}={list(cell)} is outside the {len(maze_map)}x{len(maze_map[0])} maze map: "
            f"rows 0..{len(maze_map) - 1}, cols 0..{len(maze_map[0]) - 1}."
        )
    if maze_map[r][c] != 0:
        raise ValueError(
            f"{name}={list(cell)} is in a wall (maze_map[{r}][{c}] == 1): pick a cell whose value "
            f"is 0, e.g. one of {free_cells(maze_map)[:4]}."
        )
    return (r, c)


def validate_maze(maze_map, start_cell=None, goal_cell=None) -> MazeLayout:
    """Check that ``maze_map`` is a rectangular grid of 0/1 and that start/goal are free, distinct and
    connected. Returns the normalised layout; raises ``ValueError`` with a one-line fix otherwise."""
    if (
        not isinstance(maze_map, (list, tuple))
        or len(maze_map) < 3
        or not all(isinstance(row, (list, tuple)) for row in maze_map)
    ):
        raise ValueError(f"maze_map must be a list of at least 3 rows of 0 (free) / 1 (wall), got {maze_map!r}.")
    widths = {len(row) for row in maze_map}
    if len(widths) != 1 or widths == {0}:
        raise ValueError(
            f"maze_map rows have different lengths {sorted(widths)}: every row needs the same number of cells."
        )
    bad = [
        (r, c, v) for r, row in enumerate(maze_map) for c, v in enumerate(row) if isinstance(v, bool) or v not in (0, 1)
    ]
    if bad:
        r, c, v = bad[0]
        raise ValueError(f"maze_map[{r}][{c}] = {v!r}: a maze map is a grid of 0 (free) and 1 (wall) only.")
    grid = tuple(tuple(int(v) for v in row) for row in maze_map)
    if not free_cells(grid):
        raise ValueError("maze_map has no free cell (all 1): mark at least two cells 0.")
    start = _check_cell("start_cell", start_cell, grid)
    goal = _check_cell("goal_cell", goal_cell, grid)
    if start is not None and goal is not None:
        if start == goal:
            raise ValueError(f"start_cell and goal_cell are both {list(start)}: pick two different free cells.")
        if start not in bfs_distances(grid, goal):
            raise ValueError(
                f"goal_cell {list(goal)} cannot be reached from start_cell {list(start)} "
                f"through free cells: open a path of 0s between them."
            )
    return MazeLayout(grid, start, goal)


def resolve_layout(task: str, maze_map=None, start_cell=None, goal_cell=None) -> MazeLayout:
    """The layout for a PointMaze task, with any config overrides applied and validated."""
    if task not in POINTMAZE_TASKS:
        raise ValueError(
            f"Unknown pointmaze task {task!r}: use one of {', '.join(POINTMAZE_TASKS)} "
            f"(the last with --env.maze_map, --env.start_cell, --env.goal_cell)."
        )
    if task == CUSTOM_TASK and maze_map is None:
        raise ValueError(
            f"{CUSTOM_TASK} needs a layout: pass --env.maze_map='[[1,1,1],[1,0,1],...]' "
            f"(and optionally --env.start_cell, --env.goal_cell)."
        )
    base = LAYOUTS.get(task)
    grid = maze_map if maze_map is not None else base.maze_map
    start = start_cell if start_cell is not None else (base.start_cell if base and maze_map is None else None)
    goal = goal_cell if goal_cell is not None else (base.goal_cell if base and maze_map is None else None)
    return validate_maze(grid, start, goal)
