"""The per-scene cache of narrow-band fast-marching fields that episode sampling draws candidates from."""

from __future__ import annotations

import numpy as np
import pytest

from longhot_mjx.scenes.field_cache import GeodesicCache, windowed_field
from longhot_mjx.scenes.marching import marching_field
from longhot_mjx.scenes.splits import load_grid


def test_cache_keys_on_cell_and_band_and_is_bounded():
    grid = load_grid("standard", 2000)
    cache = GeodesicCache(grid, max_fields=2)
    p = cache.centres[100]
    f1 = cache.field(p, 5.0)
    assert cache.field(p + 0.02, 5.0) is f1  # same cell
    assert cache.computed == 1
    f2 = cache.field(p, 8.0)
    assert cache.computed == 2 and f2 is not f1
    cache.field(cache.centres[200], 5.0)
    cache.field(p, 5.0)  # evicted (LRU of 2), computed again
    assert cache.computed == 4
    assert np.all(np.isinf(f1[np.isfinite(f2) & (f2 > 5.0)]))


def test_windowed_field_agrees_with_the_whole_grid():
    grid = load_grid("standard", 2003)
    cells = grid.navigable_cells()
    for c in cells[:: len(cells) // 5][:5]:
        full = marching_field(grid, grid.to_world(c))
        win = windowed_field(grid, c, 6.0)
        inside = full <= 5.9
        assert np.all(np.isfinite(win[inside]))
        np.testing.assert_allclose(win[inside], full[inside], atol=0.01)
        assert np.all(np.isinf(win[full > 6.1]))


def test_navigable_kind_is_the_occupancy_grids_own_field():
    """MultiON's episodes are sampled on `OccupancyGrid.geodesic_field`; its cache serves that field."""
    grid = load_grid("standard", 2003)
    cache = GeodesicCache(grid, kind="navigable")
    c = grid.navigable_cells()[len(grid.navigable_cells()) // 3]
    full = grid.geodesic_field(grid.to_world(c))
    win = cache.field(grid.to_world(c), 6.0)
    inside = full <= 5.9
    np.testing.assert_allclose(win[inside], full[inside], atol=0.01)
    assert np.all(np.isinf(win[full > 6.1]))
    # The pool's marching field is another one (shorter round corners).
    assert not np.allclose(windowed_field(grid, c, 6.0)[inside], full[inside], atol=0.01)
    with pytest.raises(ValueError, match="field kind 'exact' is not one of marching, navigable"):
        GeodesicCache(grid, kind="exact")
