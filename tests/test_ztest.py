"""Supersampled renders: the core's antialiased ``exact`` render against Mitsuba's
supersampled one, by a per-pixel Z-test in Mitsuba's style (its render tests compare each
pixel's mean to the reference with the estimated variance, Šidák-corrected for the number of
pixels). The core's 16x16 stratified rays per pixel are deterministic; Mitsuba's 32 seeded
passes of 16 spp give each pixel's mean and its variance (t with 31 degrees of freedom)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from spheremap.mitsuba.scene import render_ground_truth
from spheremap.scene import load_scene
from spheremap.scene.library import scene_path
from spheremap.scene.render import render_scene

ALPHA = 0.01  # the family-wise false-rejection rate of the test (Mitsuba's tests use 0.01)


@pytest.fixture(scope="module")
def supersampled():
    s = load_scene(scene_path("hdri_sphere"))
    s = dataclasses.replace(
        s,
        camera=dataclasses.replace(s.camera, samples=16, width=96, height=96),
        reference=dataclasses.replace(s.reference, passes=32),
    )
    return s, render_ground_truth(s)


def _min_p(test: np.ndarray, gt) -> tuple[float, float, float]:
    """The smallest per-pixel-channel p-value, the Šidák threshold, and the share of |z| > 3."""
    var_mean = gt.variance.astype(np.float64) / (gt.spp * gt.passes)
    assert (var_mean > 0).all()  # every pixel's footprint sees a varying environment
    z = np.abs(test.astype(np.float64) - gt.image) / np.sqrt(var_mean)
    p = 2 * stats.t.sf(z, df=gt.passes - 1)
    return float(p.min()), 1 - (1 - ALPHA) ** (1 / p.size), float((z > 3).mean())


def test_core_antialiased_exact_passes_mitsubas_z_test(supersampled):
    scene, gt = supersampled
    assert gt.mode == "supersampled"
    p, threshold, tail = _min_p(render_scene(scene, "exact", samples=256).color, gt)
    assert p > threshold, (p, threshold)
    # The |z| > 3 share matches Student's t with 31 dof (0.53%); measured 0.51%. 1.5%: three
    # times that, so a systematic bias on a few percent of the pixels would show here too.
    assert tail < 0.015, tail


def test_the_z_test_rejects_a_sphere_map(supersampled):
    # The same frame through a 64² sphere map: a real approximation error the test must see.
    scene, gt = supersampled
    small = dataclasses.replace(
        scene, approximation=dataclasses.replace(scene.approximation, size=64)
    )
    p, threshold, _ = _min_p(render_scene(small, "spheremap-pixel", samples=256).color, gt)
    assert p < threshold, (p, threshold)
