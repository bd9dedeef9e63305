"""Steel arches in the planner's surface: points labelled steel by perception are left out of the
rock the nozzle is aimed at (its radius and normals), the rock behind them is bridged, and a
label array of the wrong shape is a clear error."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.config import Config
from daemon.kinematics.geometry import angle_between
from daemon.planning.sources import surface_from_truth
from daemon.planning.surface import PlanningError, SurfaceGrid, TargetSurface, build_grid
from tests.unit.test_planning_scene import world

ARCH_S = 10.0  # the arch's station; 0.2 m wide, its flange 0.2 m inside the rock


@pytest.fixture(scope="module")
def rock(cfg: Config) -> TargetSurface:
    w = world(cfg, rough=True)
    assert w.truth is not None
    return surface_from_truth(w.truth, (8.5, 11.5), 0.04)


def with_arch(rock: TargetSurface, labelled: bool) -> TargetSurface:
    """The rock with an arch in front of it, seen as densely as a LiDAR sees a flange facing it
    (four times the rock's samples)."""
    band = np.abs(rock.station - ARCH_S) <= 0.1
    s = np.repeat(rock.station[band], 4) + np.random.default_rng(5).uniform(-0.02, 0.02, 4 * band.sum())
    a = np.repeat(rock.angle[band], 4)
    r = np.repeat(rock.radius[band], 4) - 0.2
    steel = rock.frame.point(np.clip(s, ARCH_S - 0.1, ARCH_S + 0.1), a, r)
    labels = np.r_[np.zeros(len(rock.points), bool), np.ones(len(steel), bool)]
    return TargetSurface(np.vstack([rock.points, steel]), rock.frame, rock.floor_depth,
                         rock.boom_station, rock.face_station, None, labels if labelled else None)


def grid(surface: TargetSurface) -> SurfaceGrid:
    return build_grid(surface, (9.0, 11.0), 0.05, 0.03, 0.15)


def on(g: SurfaceGrid, like: SurfaceGrid) -> tuple[np.ndarray, np.ndarray]:
    """``g``'s radius and normals at the cells of ``like`` (nearest cell: the grids' angle
    ranges differ where the arch's points widen them)."""
    i = np.clip(np.rint((like.stations - g.stations[0]) / g.ds).astype(int), 0, len(g.stations) - 1)
    da = g.angles[1] - g.angles[0]
    j = np.clip(np.rint((like.angles - g.angles[0]) / da).astype(int), 0, len(g.angles) - 1)
    return g.radius[np.ix_(i, j)], g.normal[np.ix_(i, j)]


def test_labelled_steel_is_left_out_of_the_rock_and_bridged(rock: TargetSurface) -> None:
    plain = grid(TargetSurface(rock.points, rock.frame, rock.floor_depth, rock.boom_station,
                               rock.face_station))
    r_lab, n_lab = on(grid(with_arch(rock, labelled=True)), plain)
    r_raw, _ = on(grid(with_arch(rock, labelled=False)), plain)
    at = np.abs(plain.stations - ARCH_S) <= 0.08
    ok = np.isfinite(plain.radius[at]) & np.isfinite(r_lab[at]) & np.isfinite(r_raw[at])
    # on the arch the range field is the rock behind it, bridged by the footprint-wide fit:
    # within the rock's roughness, not 0.2 m in front of it as without the labels
    d_lab = np.abs(r_lab[at][ok] - plain.radius[at][ok])
    d_raw = np.abs(r_raw[at][ok] - plain.radius[at][ok])
    assert ok.sum() > 100
    assert np.median(d_lab) < 0.02 and np.median(d_raw) > 0.15
    # the spray axes there are the rock's
    n_ok = np.isfinite(plain.normal[at][..., 0]) & np.isfinite(n_lab[at][..., 0])
    ang = np.degrees(angle_between(n_lab[at][n_ok], plain.normal[at][n_ok]))
    assert np.percentile(ang, 95) < 2.0
    # nothing changes away from the arch
    far = np.abs(plain.stations - ARCH_S) >= 0.6
    both = np.isfinite(plain.radius[far]) & np.isfinite(r_lab[far])
    assert np.abs(r_lab[far][both] - plain.radius[far][both]).max() < 2e-3
    # rock() is the surface without the steel
    assert len(with_arch(rock, labelled=True).rock().points) == len(rock.points)


def test_wrong_labels_are_a_clear_error(rock: TargetSurface) -> None:
    with pytest.raises(PlanningError, match="steel labels for"):
        TargetSurface(rock.points, rock.frame, rock.floor_depth, rock.boom_station,
                      rock.face_station, None, np.zeros(3, bool))
    only = TargetSurface(rock.points, rock.frame, rock.floor_depth, rock.boom_station,
                         rock.face_station, None, np.ones(len(rock.points), bool))
    with pytest.raises(PlanningError, match="only steel"):
        grid(only)
