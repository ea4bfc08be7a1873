"""Quantile rescaling of a source's size distribution onto a reference one, and its figure."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from qdgset.errors import ConfigError
from qdgset.objects.rescale import (
    object_size,
    plot_size_distributions,
    quantile_map,
    rescale_to_reference,
    scale_mesh,
    sizes_of,
)


def test_object_size_measures():
    box = trimesh.creation.box(extents=(0.03, 0.04, 0.12))
    assert object_size(box) == pytest.approx(0.13)
    assert object_size(box, "max_extent") == pytest.approx(0.12)
    assert object_size([0.03, 0.04, 0.12]) == pytest.approx(0.13)
    with pytest.raises(ConfigError):
        object_size(box, "volume")


def test_mapping_onto_itself_is_the_identity():
    ref = np.array([0.1, 0.2, 0.15, 0.3, 0.25])
    np.testing.assert_allclose(quantile_map(ref, ref), ref)


def test_normalised_source_takes_the_reference_distribution():
    rng = np.random.default_rng(0)
    reference = rng.lognormal(np.log(0.18), 0.35, size=400)  # YCB-like diagonals (m)
    source = rng.uniform(0.95, 1.05, size=300)  # ShapeNet-like: normalised to a unit diagonal
    res = rescale_to_reference(dict(zip([f"s{i}" for i in range(300)], source)), reference)
    np.testing.assert_allclose(res.sizes_after, res.factors * res.sizes_before)
    # order is preserved and the quantiles match the reference
    assert np.all(np.diff(res.sizes_after[np.argsort(source)]) >= 0)
    for q in (0.1, 0.25, 0.5, 0.75, 0.9):
        assert np.quantile(res.sizes_after, q) == pytest.approx(np.quantile(reference, q), rel=0.05)
    assert res.factor("s0") == pytest.approx(res.factors[0])
    d = res.to_dict()
    assert d["objects"][0]["name"] == "s0" and set(d["objects"][0]) == {"name", "size_before", "size_after", "factor"}


def test_ties_share_a_factor_and_bad_input():
    res = rescale_to_reference([1.0, 1.0, 2.0], [0.1, 0.2, 0.3])
    assert res.factors[0] == res.factors[1]
    with pytest.raises(ConfigError):
        rescale_to_reference([], [0.1])
    with pytest.raises(ConfigError):
        rescale_to_reference([1.0, -1.0], [0.1])
    with pytest.raises(ConfigError):
        rescale_to_reference([1.0], [np.nan])


def test_rescaling_meshes_keeps_the_frame():
    meshes = {
        "big": trimesh.creation.box(extents=(0.6, 0.6, 0.6)),
        "small": trimesh.creation.icosphere(radius=0.2),
    }
    ref = [0.05, 0.1]
    res = rescale_to_reference(sizes_of(meshes), ref)
    scaled = {n: scale_mesh(m, res.factor(n)) for n, m in meshes.items()}
    # two objects sit at probabilities 1/4 and 3/4, exactly the two reference values' positions
    assert object_size(scaled["small"]) == pytest.approx(0.05)
    assert object_size(scaled["big"]) == pytest.approx(0.1)
    for n, m in scaled.items():
        np.testing.assert_allclose(m.vertices, meshes[n].vertices * res.factor(n))
    with pytest.raises(ConfigError):
        scale_mesh(meshes["big"], 0.0)


def test_figure_is_written_with_labelled_axes(tmp_path):
    rng = np.random.default_rng(1)
    res = rescale_to_reference(rng.uniform(0.9, 1.1, 50), rng.lognormal(np.log(0.2), 0.3, 40),
                               source_name="ShapeNet", reference_name="YCB")
    path = tmp_path / "sizes.png"
    fig = plot_size_distributions(res, path, title="ShapeNet onto YCB")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    labels = [ax.get_xlabel() for ax in fig.axes]
    assert all("(m)" in lbl for lbl in labels)
    assert all(ax.get_ylabel() for ax in fig.axes)
    legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert any("YCB" in t for t in legend) and any("ShapeNet before" in t for t in legend)
