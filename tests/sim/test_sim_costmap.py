"""The expert's cost-to-go grid: path distances around obstacles, between nodes, beyond the edge."""

import numpy as np

from sli.sim.costmap import CostToGo
from sli.sim.geometry import Obstacles

GOAL = np.array([0.0, 0.0, 0.0])


def _grid(obstacles: Obstacles) -> CostToGo:
    return CostToGo(obstacles, GOAL, inflate=0.2, points=np.array([[-3.0, 0.0]]))


def test_a_box_in_the_way_lengthens_the_path():
    box = Obstacles(boxes=[[-1.5, 0.0, 0.2, 1.0, 0.0]])
    x, y = np.array([-3.0, 0.0]), np.array([0.0, 2.5])
    free, around = _grid(Obstacles()).value(x, y), _grid(box).value(x, y)
    assert np.allclose(free, [3.0, 2.5], atol=0.05)
    assert around[0] > 3.5 and abs(around[1] - free[1]) < 1e-9


def test_between_nodes_the_value_is_bilinear():
    grid = _grid(Obstacles())
    x0, y0 = grid.origin + grid.res * np.array([12, 7])
    nodes = grid.value(
        x0 + grid.res * np.array([0, 1, 0, 1]), y0 + grid.res * np.array([0, 0, 1, 1])
    )
    mid = grid.value(np.array([x0 + grid.res / 2]), np.array([y0 + grid.res / 2]))
    assert np.isclose(mid[0], nodes.mean())


def test_beyond_the_grid_the_straight_distance_to_its_edge_is_added():
    grid = _grid(Obstacles())
    cols = grid.values.shape[1]
    edge_x = grid.origin[0] + grid.res * (cols - 1)
    y = np.array([0.0, 0.0, 0.5])
    on_edge, beyond = grid.value(np.full(3, edge_x), y), grid.value(np.full(3, edge_x + 3.0), y)
    assert np.allclose(beyond - on_edge, 3.0)
    # All inside: nothing added to the 8-connected path length (1 m straight, 0.5 m diagonal).
    inside = grid.value(np.array([-1.0]), np.array([0.5]))
    assert np.isclose(inside[0], 0.5 + 0.5 * np.sqrt(2.0))
