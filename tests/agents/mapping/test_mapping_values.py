"""Semantic value layers: running means, max layers, combination, smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from agents.mapping.values import MaxLayer, MeanLayer, ValueMaps
from commcp_runtime.grid import GridSpec

SPEC = GridSpec.from_bounds(0.0, 0.0, 10.0, 8.0)


def test_value_map_peaks_where_the_high_value_was_written() -> None:
    maps = ValueMaps(SPEC)
    maps.write_own("q1", (2.0, 2.0), 0.2)
    maps.write_own("q1", (7.0, 5.0), 0.9)
    maps.write_own("q1", (4.0, 6.0), 0.4)
    final = maps.final(["q1"])
    peak = np.unravel_index(int(np.argmax(final)), final.shape)
    np.testing.assert_allclose(SPEC.centres_xy(np.array(peak)), (7.0, 5.0), atol=0.11)
    assert final[SPEC.index_xy(7.0, 5.0)] < 0.9  # smoothed (σ = 5 voxels) ...
    assert final[SPEC.index_xy(7.0, 5.0)] > final[SPEC.index_xy(2.0, 2.0)]  # ... order kept


def test_own_values_are_running_means_in_a_1m_disc() -> None:
    layer = MeanLayer(SPEC)
    layer.write_disc((5.0, 4.0), 1.0)
    layer.write_disc((5.0, 4.0), 0.5)
    values = layer.values()
    assert values[SPEC.index_xy(5.0, 4.0)] == pytest.approx(0.75)
    assert values[SPEC.index_xy(5.9, 4.0)] == pytest.approx(0.75)
    assert values[SPEC.index_xy(6.2, 4.0)] == 0.0


def test_communicated_values_keep_the_max_even_when_negative() -> None:
    layer = MaxLayer(SPEC)
    layer.write_disc((5.0, 4.0), -0.5)
    assert layer.values()[SPEC.index_xy(5.0, 4.0)] == pytest.approx(-0.5)
    layer.write_disc((5.0, 4.0), 1.2)
    layer.write_disc((5.0, 4.0), 0.3)
    assert layer.values()[SPEC.index_xy(5.0, 4.0)] == pytest.approx(1.2)


def test_sv_is_max_of_own_and_com_then_mean_over_open_questions() -> None:
    maps = ValueMaps(SPEC, sigma_cells=0.0)  # no smoothing: exact values
    maps.write_own("a", (5.0, 4.0), 0.4)
    maps.write_com("a", (5.0, 4.0), 0.6)
    maps.write_own("b", (5.0, 4.0), 0.8)
    maps.write_com("b", (5.0, 4.0), 0.1)
    cell = SPEC.index_xy(5.0, 4.0)
    assert maps.question("a").combined()[cell] == pytest.approx(0.6)
    assert maps.final(["a", "b"])[cell] == pytest.approx(0.7)
    assert maps.final(["b"])[cell] == pytest.approx(0.8)
    assert maps.final([]).max() == 0.0
    assert maps.final(["never-seen"]).max() == 0.0


def test_smoothed_layer_spreads_but_keeps_mass_inside() -> None:
    layer = MeanLayer(SPEC)
    layer.write_disc((5.0, 4.0), 1.0)
    raw, smooth = layer.values(), layer.smoothed()
    assert smooth.sum() == pytest.approx(raw.sum(), rel=1e-6)
    assert smooth[SPEC.index_xy(6.5, 4.0)] > 0.0 == raw[SPEC.index_xy(6.5, 4.0)]


def test_final_maps_kept_up_to_date_equal_those_computed_whole() -> None:
    """The cached final maps, with and without messages, brought up to date by the windows
    written since, hold exactly the values of a map computed whole from the layers."""
    from agents.mapping.values import smooth

    spec = GridSpec.from_bounds(0.0, 0.0, 30.0, 20.0)  # large enough for windowed updates
    maps, rng = ValueMaps(spec), np.random.default_rng(3)
    ids = ("a", "b")
    for step in range(12):
        for _ in range(3):
            xy = (float(rng.uniform(0.5, 29.5)), float(rng.uniform(0.5, 19.5)))
            qid = ids[int(rng.integers(2))]
            if rng.random() < 0.7:
                maps.write_own(qid, xy, float(rng.random()))
            else:
                maps.write_com(qid, xy, float(rng.random()))
        own = sum((maps.question(q).own.values() for q in ids), spec.zeros_xy(np.float64)) / len(ids)
        both = sum((maps.question(q).combined() for q in ids), spec.zeros_xy(np.float64)) / len(ids)
        assert np.array_equal(maps.final_own(ids), smooth(own, maps.sigma_cells)), step
        assert np.array_equal(maps.final(ids), smooth(both, maps.sigma_cells)), step
