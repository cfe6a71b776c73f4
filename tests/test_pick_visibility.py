"""The pick policy (measured support, not a per-cell flag) and the line of sight over a DEM with sigma_z."""

import numpy as np
import pytest

from pipeline.errors import TargetRefused
from pipeline.formats.geotiff import GridSpec
from pipeline.inputs.settings import GridSettings, PickSettings
from pipeline.inputs.targets import Target
from pipeline.products.terrain import TerrainProducts
from stages.pick.picking import pick
from stages.terrain.grid import make_grids

C = 0.02


def _terrain(dem, sigma, filled):
    g = GridSpec(-2.0, -2.0, C, dem.shape[0], dem.shape[1])
    return TerrainProducts(g, dem.astype(np.float32), sigma.astype(np.float32), filled.astype(np.uint8),
                           np.full(dem.shape, 0.5, np.float32), None)


def _gridded_plane(holes):
    """A DEM gridded from points on the plane up = 0.1 + 0.05 n, with point-free discs ((n, e), radius)."""
    rng = np.random.default_rng(3)
    ne = rng.uniform(-2, 2, (60000, 2))
    empty_cell = (np.abs(ne[:, 0] - 0.5) < 0.011) & (np.abs(ne[:, 1] + 0.5) < 0.011)
    ne = ne[~empty_cell]
    for (hn, he), r in holes:
        ne = ne[np.hypot(ne[:, 0] - hn, ne[:, 1] - he) > r]
    up = 0.1 + 0.05 * ne[:, 0]
    gs = GridSettings(cell_m=C, half_extent_m=2.0, max_range_m=3.0)
    g = make_grids(ne[:, 0], ne[:, 1], up, np.full(len(up), 90, np.uint8), np.full(len(up), 0.005, np.float32), gs,
                   np.zeros(2))
    return TerrainProducts(g.grid, g.dem, g.sigma_z, g.filled, g.dom, None)


def _pick(terrain, n, e, force=False):
    t = Target(id="t", site_ned_m=(n, e, 0.0), range_m=(1.0, 10.0))
    return pick(t, None, None, None, terrain, force=force, settings=PickSettings())


def test_single_filled_cell_between_measured_ones_is_pickable():
    dem = np.full((201, 201), 0.3)
    sig = np.full(dem.shape, 0.005)
    filled = np.zeros(dem.shape)
    i, j = 100, 100  # site (0, 0)
    filled[i, j] = 1
    sig[i, j] = np.hypot(0.005, 0.5 * C)  # a filled cell's sigma grows with its distance to data
    pt = _pick(_terrain(dem, sig, filled), 0.0, 0.0)
    assert pt.detail["filled"] and pt.detail["measured_cells"] == pt.detail["footprint_cells"] - 1
    assert 0.3 - 1e-6 < -pt.site_ned_m[2] < 0.3 + 1e-6 and 0.009 < pt.detail["sigma_z_m"] < 0.012


def test_gridded_gaps_pickable_shadow_refused_with_support_and_nearest_point():
    terrain = _gridded_plane(holes=[((0.0, 0.0), 0.10)])  # a 20-cm occlusion shadow at the origin
    # the empty cell at (0.5, -0.5) is measured by its neighbours: pickable, height right
    pt = _pick(terrain, 0.5, -0.5)
    assert abs(-pt.site_ned_m[2] - 0.125) < 0.002 and pt.detail["measured_fraction"] > 0.9
    # the shadow's centre: no measured support within the footprint; the nearest data ~10 cm off
    with pytest.raises(TargetRefused) as e:
        _pick(terrain, 0.0, 0.0)
    msg = e.value.reason
    assert e.value.check == "pick" and "the DEM has no measured ground within 0.04 m of the spot" in msg
    near = float(msg.split("the nearest measured ground is ")[1].split(" m")[0])
    assert 0.08 <= near <= 0.12
    # forced, the filled height is taken, with its large sigma
    pt = _pick(terrain, 0.0, 0.0, force=True)
    assert abs(-pt.site_ned_m[2] - 0.1) < 0.01 and pt.detail["sigma_z_m"] > 0.04
    # on the shadow's edge, enough of the footprint is measured; 3 cm inside it, not
    assert _pick(terrain, 0.0, 0.10).detail["measured_fraction"] >= 0.3
    with pytest.raises(TargetRefused):
        _pick(terrain, 0.0, 0.07)


def test_uncertain_height_refused():
    dem = np.full((201, 201), 0.3)
    sig = np.full(dem.shape, 0.2)
    with pytest.raises(TargetRefused) as e:
        _pick(_terrain(dem, sig, np.zeros(dem.shape)), 0.3, 0.3)
    assert "too uncertain" in e.value.reason and "0.200 m" in e.value.reason


def _flat_with_rock(rock_h=0.42):
    """Flat ground at 0 up over [-2, 10] x [-2, 2] m with a 0.42 m rock (a 0.3 m wide bump) at N 6, E 0."""
    g = GridSpec(-2.0, -2.0, C, 601, 201)
    nn, ee = np.meshgrid(g.north, g.east, indexing="ij")
    dem = rock_h * np.clip(1 - (np.hypot(nn - 6.0, ee) / 0.15) ** 2, 0, None)
    sig = np.full(dem.shape, 0.004)
    return TerrainProducts(g, dem.astype(np.float32), sig.astype(np.float32), np.zeros(dem.shape, np.uint8),
                           np.full(dem.shape, 0.5, np.float32), None)


def test_blocker_named_with_its_real_height_and_place():
    t = _flat_with_rock()
    mscam = np.array([0.0, 0.0, -1.9])
    ok, why = t.visibility(mscam, np.array([7.0, 0.0, 0.0]), target_sigma_m=0.01)
    los = t.line_of_sight(mscam, np.array([7.0, 0.0, 0.0]), target_sigma_m=0.01)
    assert not ok and not los.clear
    b = los.blocker
    assert 0.40 < b.height_m < 0.44 and abs(b.north_m - 6.0) < 0.03 and abs(b.east_m) < 0.03
    assert "0.42 m high feature" in why and "N 6.00 E 0.00" in why
    assert 0.05 < los.blocked_m < 0.3 and 0.1 < los.max_depth_m < 0.42 and los.max_depth_sigma > 10
    # the same target with the rock 5 cm high is seen over it
    assert _flat_with_rock(0.05).visibility(mscam, np.array([7.0, 0.0, 0.0]), 0.01)[0]


def test_grazing_line_of_sight_tolerates_the_target_sigma():
    """A target 15 mm below the DEM seen at 22 deg: the DEM rises above the ray a few cm before
    the target, by less than the combined sigma -- clear; 10 cm below, it is hidden."""
    g = GridSpec(-2.0, -2.0, C, 601, 201)
    dem = np.zeros((g.n_north, g.n_east), np.float32)
    t = TerrainProducts(g, dem, np.full(dem.shape, 0.006, np.float32), np.zeros(dem.shape, np.uint8), dem + 0.5, None)
    target = np.array([4.7, 0.0, 0.015])  # 15 mm below the DEM
    mscam = np.array([0.0, 0.0, -1.9])  # atan(1.9 / 4.7) = 22 deg
    assert t.visibility(mscam, target, target_sigma_m=0.01)[0]
    fixed = t.line_of_sight(mscam, target, target_sigma_m=0.0, k_sigma=0.0)
    assert not fixed.clear and fixed.first_block_m > 4.9  # a fixed tolerance would call it occluded
    los = t.line_of_sight(mscam, np.array([4.7, 0.0, 0.10]), target_sigma_m=0.01)
    assert not los.clear and 0.1 < los.blocked_m < 0.3 and "the ground itself" in los.describe()


def test_blocker_found_next_to_nodata():
    """The DEM has holes around the blocker (its shadow): the blocker is still named right."""
    t = _flat_with_rock()
    dem = t.dem.copy()
    nn, ee = np.meshgrid(t.grid.north, t.grid.east, indexing="ij")
    dem[(nn > 6.15) & (nn < 6.6) & (np.abs(ee) < 0.3)] = np.nan  # the shadow behind the rock
    t2 = TerrainProducts(t.grid, dem, t.sigma_z, t.filled, t.dom, None)
    los = t2.line_of_sight(np.array([0.0, 0.0, -1.9]), np.array([7.0, 0.0, 0.0]), target_sigma_m=0.01)
    assert not los.clear and los.unknown_m > 0.3 and 0.40 < los.blocker.height_m < 0.44
    assert "over no DEM data" in los.describe()


def _far_field(gap_halfwidth_m, kernel_m, disc_m=0.0):
    """A flat DEM at 0.2 m whose measured nodes were fitted with ``kernel_m`` kernels (the far field:
    navcam rows cells apart), with a filled strip |N| <= gap_halfwidth_m and a filled disc of radius disc_m
    at (0, 1), the filled nodes' sigma growing with their distance to data."""
    g = GridSpec(-2.0, -2.0, C, 201, 201)
    nn, ee = np.meshgrid(g.north, g.east, indexing="ij")
    hole = (np.abs(nn) <= gap_halfwidth_m + 1e-9) | (np.hypot(nn, ee - 1.0) <= disc_m + 1e-9)
    dist = np.maximum(gap_halfwidth_m - np.abs(nn), disc_m - np.hypot(nn, ee - 1.0)) + C
    sig = np.where(hole, np.hypot(0.03, 0.5 * dist), 0.03)
    dem = np.full(nn.shape, 0.2)
    kern = np.where(hole, np.nan, kernel_m)
    return TerrainProducts(g, dem.astype(np.float32), sig.astype(np.float32), hole.astype(np.uint8),
                           np.full(dem.shape, 0.5, np.float32), None, kern.astype(np.float32))


def test_far_field_gap_of_one_pixel_row_pickable_shadow_refused():
    """Support is judged over the footprint or the DEM's resolution there (the nearest measured node's
    fit kernel), whichever is larger: three missing rows between 8-cm-kernel rows are the sampling, not a hole;
    the same gap among 2-cm-kernel nodes, and a 20-cm shadow among 8-cm ones, are refused."""
    pt = _pick(_far_field(0.03, 0.08), 0.0, 0.0)
    assert pt.detail["filled"] and 0.079 < pt.detail["support_radius_m"] < 0.081
    assert 0.3 <= pt.detail["measured_fraction"] < 0.6 and 0.03 < pt.detail["sigma_z_m"] < 0.06
    assert abs(-pt.site_ned_m[2] - 0.2) < 1e-6
    with pytest.raises(TargetRefused) as e:  # near field: the 4-cm footprint, 0 measured
        _pick(_far_field(0.03, 0.02), 0.0, 0.0)
    assert "DEM cells with a height within 0.04 m of the spot are measured ground" in e.value.reason
    with pytest.raises(TargetRefused) as e:  # a 20-cm shadow in the far field
        _pick(_far_field(0.0, 0.08, disc_m=0.10), 0.0, 1.0)
    assert "the DEM has no measured ground within 0.08 m of the spot" in e.value.reason


def test_a_rock_crest_seen_from_one_side_is_pickable_a_filled_shadow_is_not():
    """Measured up to the crest (site N <= 0), no data beyond it (the rock's own shadow): a target 3 cm past the
    crest has a quarter of its footprint measured and the rest without data, which neither supports nor counts
    against it -> pickable, its height snapped from the crest (3 cm past it here).  The same footprint with the shadow *filled*
    (interpolated heights) has a quarter measured of the cells with a height -> refused."""
    n_nodes = 201
    north = -2.0 + C * np.arange(n_nodes)
    dem = np.full((n_nodes, n_nodes), 0.4)
    sig = np.full(dem.shape, 0.005)
    beyond = north > 1e-9
    shadow = dem.copy()
    shadow[beyond, :] = np.nan
    pt = _pick(_terrain(shadow, sig, np.zeros(dem.shape)), 0.03, 0.0)
    assert 0.4 - 1e-6 < -pt.site_ned_m[2] < 0.4 + 1e-6 and 0.029 < pt.detail["snapped_m"] <= 0.031
    assert pt.detail["measured_cells"] == pt.detail["footprint_cells"] == 3 and pt.detail["measured_fraction"] == 1.0
    filled = np.zeros(dem.shape)
    filled[beyond, :] = 1
    with pytest.raises(TargetRefused) as e:
        _pick(_terrain(dem, sig, filled), 0.03, 0.0)
    assert e.value.check == "pick" and "too little measured ground" in e.value.reason


def _crest_with_filled_shadow():
    """A rock's crest as the navcams saw it: measured nodes up to site N = 0 on the crest line (up 0.40 + 0.1 E,
    sigma 5 mm), and beyond it (N > 0, the shadow behind the crest) filled nodes interpolated from the ground
    behind the rock, 6 cm lower, with a filled node's large sigma."""
    n_nodes = 201
    g = GridSpec(-2.0, -2.0, C, n_nodes, n_nodes)
    nn, ee = np.meshgrid(g.north, g.east, indexing="ij")
    beyond = nn > 1e-9
    dem = np.where(beyond, 0.34, 0.40 + 0.1 * ee)
    sig = np.where(beyond, 0.04, 0.005)
    return TerrainProducts(g, dem.astype(np.float32), sig.astype(np.float32), beyond.astype(np.uint8),
                           np.full(dem.shape, 0.5, np.float32), None)


def test_a_crest_pick_takes_the_measured_nodes_not_the_filled_shadow():
    """Half a cell past the crest, the bilinear stencil holds two measured crest nodes and two filled ones
    6 cm lower: the pick's height is the crest's (the measured nodes' bilinear, renormalised), with their sigma;
    the plain bilinear of all four would be 3 cm low.  Where the stencil holds filled nodes only, forced, the
    filled height is taken and said so."""
    t = _crest_with_filled_shadow()
    n, e = 0.01, 0.005
    assert float(t.height_at(n, e)[0]) < 0.375  # what the plain bilinear gives: the crest mixed with the shadow
    pt = _pick(t, n, e)
    h = -pt.site_ned_m[2]
    assert 0.4005 - 1e-5 < h < 0.4005 + 1e-5 and pt.detail["height_from"] == "measured nodes"
    assert 0.0049 < pt.detail["sigma_z_m"] < 0.0051 and 0.3 <= pt.detail["measured_fraction"] < 0.7
    # the surface itself: half the bilinear weight on measured nodes
    s = t.surface_at(n, e)
    assert 0.49 < s.measured_weight < 0.51 and not s.from_filled
    # three cells past the crest, no measured node in the stencil nor the footprint: refused; forced, the fill
    with pytest.raises(TargetRefused):
        _pick(t, 0.05, e)
    pt = _pick(t, 0.05, e, force=True)
    assert 0.34 - 1e-5 < -pt.site_ned_m[2] < 0.34 + 1e-5 and pt.detail["height_from"] == "filled nodes"
    assert 0.039 < pt.detail["sigma_z_m"] < 0.041


def test_a_spot_without_height_snaps_to_the_measured_crest_not_the_nearer_fill():
    """Past the crest: one row of filled nodes (6 cm low), then no data.  A target whose stencil has no height
    snaps to the nearest *measured* node (the crest, 3 cm away), not to the filled row 1 cm away."""
    t = _crest_with_filled_shadow()
    dem = t.dem.copy()
    dem[t.grid.north > 0.03] = np.nan
    t2 = TerrainProducts(t.grid, dem, t.sigma_z, t.filled, t.dom, None)
    pt = _pick(t2, 0.03, 0.0)
    assert 0.40 - 1e-5 < -pt.site_ned_m[2] < 0.40 + 1e-5 and pt.detail["height_from"] == "measured node"
    assert 0.029 < pt.detail["snapped_m"] < 0.031 and 0.0049 < pt.detail["sigma_z_m"] < 0.0051
    # without a measured node within snap_m (all filled down to N -0.1), the nearest filled one, forced
    filled = (t.grid.north[:, None] > -0.1) & np.ones((1, t.grid.n_east), bool)
    far = TerrainProducts(t.grid, dem, t.sigma_z, filled.astype(np.uint8), t.dom, None)
    pt = _pick(far, 0.03, 0.0, force=True)
    assert pt.detail["height_from"] == "filled node" and 0.009 < pt.detail["snapped_m"] < 0.011
    assert 0.34 - 1e-5 < -pt.site_ned_m[2] < 0.34 + 1e-5


def _far_field_without_data(gap_halfwidth_m, kernel_m):
    """A DEM at 0.2 + 0.05 N m measured with ``kernel_m`` kernels, and a strip |N| <= gap_halfwidth_m without
    any height (not filled: no fit good enough there), as between far-field pixel rows."""
    g = GridSpec(-2.0, -2.0, C, 201, 201)
    nn, _ = np.meshgrid(g.north, g.east, indexing="ij")
    gap = np.abs(nn) <= gap_halfwidth_m + 1e-9
    dem = np.where(gap, np.nan, 0.2 + 0.05 * nn)
    kern = np.where(gap, np.nan, kernel_m)
    return TerrainProducts(g, dem.astype(np.float32), np.full(nn.shape, 0.03, np.float32), np.zeros(nn.shape, np.uint8),
                           np.full(nn.shape, 0.5, np.float32), None, kern.astype(np.float32))


def test_a_far_field_spot_without_height_snaps_over_one_pixel_footprint():
    """No height at the spot, the nearest measured node 7 cm off (past ``snap_m`` = 6 cm): among 8-cm-kernel
    nodes (the far field) that is one pixel footprint and the pick snaps to it, saying how far; among
    2-cm-kernel nodes the same gap is a hole and the pick is refused."""
    pt = _pick(_far_field_without_data(0.06, 0.08), 0.01, 0.0)
    assert 0.069 < pt.detail["snapped_m"] < 0.071 and 0.079 < pt.detail["snap_radius_m"] < 0.081
    assert pt.detail["height_from"] == "measured node" and abs(-pt.site_ned_m[2] - 0.204) < 1e-6  # the node at N 0.08
    # a wider footprint (16-cm kernels): the node 11 cm off lies beyond a search window sized by snap_m alone
    pt = _pick(_far_field_without_data(0.10, 0.16), 0.01, 0.0)
    assert 0.109 < pt.detail["snapped_m"] < 0.111 and 0.159 < pt.detail["snap_radius_m"] < 0.161
    assert abs(-pt.site_ned_m[2] - 0.206) < 1e-6  # the node at N 0.12
    with pytest.raises(TargetRefused) as e:
        _pick(_far_field_without_data(0.06, 0.02), 0.01, 0.0)
    msg = e.value.reason
    assert "the DEM has no height" in msg and "inside the DEM's area but the navcams did not see it" in msg
    assert "the nearest measured ground is 0.07 m away, at site N 0.08 E 0.00" in msg
    assert "move the pick to the measured ground at site N 0.08 E 0.00, or run with --force" in msg


def test_pixel_footprint_hand_computed():
    """Flat DEM at up 0, navcams at up 1.6 m, f 2000 px, the spot 10 m north: slant^2 / (f h) =
    (100 + 2.56) / 3200 = 3.205 cm (level ground: the cap is the value itself).  On a plane rising away at 0.05 (up = 0.2 + 0.05 N), 13 m out from a head at
    up 1.8: slant 13.108 m, sin(incidence) = |(-0.05, 0, 1) . (13.01, 0, -1.5995)| / (1.00125 x 13.108)
    = 0.17144, footprint 13.108 / 2000 / 0.17144 = 3.823 cm (under level ground's 5.37 cm).  No recorded
    viewpoint: None."""
    g = GridSpec(-2.0, -2.0, C, 1201, 201)  # north -2 .. 22 m
    flat = np.zeros((g.n_north, g.n_east), np.float32)
    t = TerrainProducts(g, flat, flat + 0.01, flat.astype(np.uint8), flat + 0.5, None, None, (0.0, 0.0, 1.6), 2000.0)
    assert 0.03204 < t.pixel_footprint_at(10.0, 0.0) < 0.03206
    nn = g.north[:, None] + 0 * g.east[None, :]
    slope = TerrainProducts(g, (0.2 + 0.05 * nn).astype(np.float32), flat + 0.01, flat.astype(np.uint8), flat + 0.5, None,
                            None, (-13.0, 0.0, 1.8), 2000.0)
    assert 0.03820 < slope.pixel_footprint_at(0.01, 0.0) < 0.03826
    assert TerrainProducts(g, flat, flat, flat.astype(np.uint8), flat, None).pixel_footprint_at(10.0, 0.0) is None

    def falling(rate):
        return TerrainProducts(g, (0.2 - rate * nn).astype(np.float32), flat + 0.01, flat.astype(np.uint8), flat + 0.5,
                               None, None, (-13.0, 0.0, 1.8), 2000.0)

    # falling away at 0.1, steeper than level ground but less than the 7-degree line of sight: sin(incidence)
    # |(0.1, 0, 1) . (13.01, 0, -1.601)| / (1.005 x 13.108) = 0.0228 would give 28.8 cm; level ground there,
    # slant^2 / (f (1.8 - 0.199)) = 171.82 / 3202 = 5.366 cm, caps it
    assert 0.05362 < falling(0.1).pixel_footprint_at(0.01, 0.0) < 0.05370
    # falling away at 0.2, steeper than the line of sight (its back to the navcams): level ground, slant^2 /
    # (f (1.8 - 0.198)) = (169.26 + 2.5664) / 3204 = 5.363 cm
    assert 0.05359 < falling(0.2).pixel_footprint_at(0.01, 0.0) < 0.05367
    # the plane through measured nodes only: on a steep face facing the navcams, all of it filled, the
    # level-ground value at the mean height 0.2 m stands, (100 + 1.96) / (2000 x 1.4) = 3.641 cm (its plane,
    # rising at 2 towards the navcams' view, would give 10.0975 / 2000 / 0.948 = 0.53 cm)
    face = TerrainProducts(g, (0.2 + 2.0 * (nn - 10.0)).astype(np.float32), flat + 0.01, np.ones(flat.shape, np.uint8),
                           flat + 0.5, None, None, (0.0, 0.0, 1.6), 2000.0)
    assert 0.03638 < face.pixel_footprint_at(10.0, 0.0) < 0.03644
    assert TerrainProducts(g, flat * np.nan, flat, flat.astype(np.uint8), flat, None, None, (0.0, 0.0, 1.6),
                           2000.0).pixel_footprint_at(10.0, 0.0) is None  # no heights


def test_a_gap_within_two_pixel_footprints_is_the_sampling_wider_is_a_hole():
    """The 2-cm-kernel DEM with a strip of no data and its nearest measured node 7 cm off (refused above) seen
    from 13 m: with f 2000 px one pixel row spans 3.82 cm of that ground, a 5-px SGBM block two rows either
    side of its centre (7.65 cm), so the spot took part in that node's match: it snaps, the support radius is
    the two footprints.  With f 2400 px (3.19 cm, 6.37 cm < 7 cm) it is a hole again, refused."""
    base = _far_field_without_data(0.06, 0.02)

    def seen(f_px):
        return TerrainProducts(base.grid, base.dem, base.sigma_z, base.filled, base.dom, None, base.kernel_m,
                               (-13.0, 0.0, 1.8), f_px)

    pt = _pick(seen(2000.0), 0.01, 0.0)
    assert 0.0381 < pt.detail["pixel_footprint_m"] < 0.0384 and 0.0763 < pt.detail["support_radius_m"] < 0.0767
    assert 0.069 < pt.detail["snapped_m"] < 0.071 and pt.detail["height_from"] == "measured node"
    with pytest.raises(TargetRefused) as e:
        _pick(seen(2400.0), 0.01, 0.0)
    assert "the DEM has no height" in e.value.reason and "no measured ground within 0.06 m of the spot" in e.value.reason


def test_far_field_shadows_stay_refused_with_the_pixel_footprint():
    """Seen from 14 m (f 2375 px, head 1.8 m up): on the level DEM at 0.2 m one pixel spans 5.2 cm, the support
    radius is 10.4 cm, and a 20-cm filled shadow among 8-cm-kernel nodes is still a hole, refused at its centre
    (9 % measured); on the DEM rising away at 0.05 (3.6 cm, radius 7.3 cm) a 24-cm strip without data is refused
    (nearest data 12 cm) while a 12-cm strip, two pixel rows' worth from its middle, snaps 7 cm."""
    def seen(t):
        return TerrainProducts(t.grid, t.dem, t.sigma_z, t.filled, t.dom, None, t.kernel_m, (-14.0, 1.0, 1.8), 2375.0)

    with pytest.raises(TargetRefused) as e:  # filled shadow
        _pick(seen(_far_field(0.0, 0.08, disc_m=0.10)), 0.0, 1.0)
    assert "too little measured ground" in e.value.reason and "within 0.10 m of the spot are measured ground (9 %" \
        in e.value.reason
    nodata = _far_field_without_data(0.10, 0.08)  # a 24-cm strip without data (|N| <= 0.10, nodes 2 cm apart)
    with pytest.raises(TargetRefused) as e:
        _pick(seen(nodata), 0.0, 1.0)
    assert "the DEM has no height" in e.value.reason and "nearest measured ground is 0.12 m away" in e.value.reason
    pt = _pick(seen(_far_field_without_data(0.06, 0.02)), 0.01, 1.0)  # a 12-cm strip: snapped
    assert 0.0725 < pt.detail["support_radius_m"] < 0.0733 and 0.069 < pt.detail["snapped_m"] < 0.071


def _crest_then_shadow(shadow=(5.94, 6.8), rock_h=0.25):
    """Flat ground at 0 up with a rock bump at N 6 (``rock_h`` high, 0.3 m wide) whose back, from the crest on,
    lies in the navcams' shadow: no DEM over ``shadow`` (N, m) across the line E = 0."""
    t = _flat_with_rock(rock_h)
    dem = t.dem.copy()
    nn, ee = np.meshgrid(t.grid.north, t.grid.east, indexing="ij")
    dem[(nn > shadow[0]) & (nn < shadow[1]) & (np.abs(ee) < 0.3)] = np.nan
    return TerrainProducts(t.grid, dem, t.sigma_z, t.filled, t.dom, None)


def test_a_target_in_the_shadow_behind_a_crest_is_not_confirmed():
    """Seen from 1.9 m up at N 0, a target on the ground at N 7 in the rock's shadow (no DEM from N 5.94 on):
    the ray passes 8 cm over the last measured node of the rock (N 5.94, 0.21 m up) and then, by hand, below
    that height by 3 sigma (4 mm each) from N 6.27 on (1.9 (1 - N / 7) < 0.21 - 0.012), over ground the
    navcams did not see -- not confirmed, the rock named.  With the shadow ending at N 6.8 (the target on
    measured ground) it is clear; so is a target in a hole in flat ground, and a
    line whose only gap lies under the mast.  A rising ray to a target above unseen ground is judged
    against the target's height."""
    mscam, target = np.array([0.0, 0.0, -1.9]), np.array([7.0, 0.0, 0.0])
    t = _crest_then_shadow((5.94, 7.5))
    los = t.line_of_sight(mscam, target, target_sigma_m=0.0)
    assert not los.clear and los.first_block_m is None  # nothing measured is in the way
    L = float(np.hypot(7.0, 1.9))
    from_n = los.unseen_from_m / L * 7.0
    assert 6.24 < from_n < 6.30  # where the ray drops below the crest's height
    assert abs(los.unseen_m / L * 7.0 - (7.0 - from_n)) < 0.03  # ... to the target
    why = t.visibility(mscam, target, 0.0)[1]
    assert "cannot be confirmed" in why and "occlusion shadow" in why and "0.21 m up at site N 5.94 E 0.00" in why
    assert "on a 0.2" in why  # the rock's height above the local ground
    assert 0.2 < los.blocker.height_m < 0.26 and abs(los.blocker.north_m - 5.94) < 0.05
    # the target's sigma carried along the ray widens the margin: 10 cm of it clears the line
    assert t.visibility(mscam, target, 0.10)[0]
    # the target on measured ground past the shadow: clear
    assert _crest_then_shadow((5.94, 6.8)).visibility(mscam, target, 0.0)[0]
    # a target in a hole in flat ground, and a gap under the mast only
    assert _crest_then_shadow((6.3, 7.5), rock_h=0.0).visibility(mscam, target, 0.0)[0]
    assert _crest_then_shadow((-3.0, 0.8), rock_h=0.0).visibility(mscam, target, 0.0)[0]
    # looking up from 0.3 m at a target 1 m up on a ledge at N 3, over ground unseen from N 2.5 on: the ray
    # (0.88 m up at N 2.5) is below the target's height over the gap: not confirmed; over measured ground
    # all the way, clear
    ledge = _crest_then_shadow((2.5, 3.5), rock_h=0.0)
    low, up = np.array([0.0, 0.0, -0.3]), np.array([3.0, 0.0, -1.0])
    ok, why = ledge.visibility(low, up, 0.0)
    assert not ok and "below the target's own height" in why and "N 2." not in why
    # no DEM anywhere on the line: judged against the target alone (a falling ray is clear)
    empty = TerrainProducts(ledge.grid, np.full(ledge.dem.shape, np.nan, np.float32), ledge.sigma_z, ledge.filled,
                            ledge.dom, None)
    assert empty.visibility(mscam, target, 0.0)[0] and not empty.visibility(low, up, 0.0)[0]
    assert _flat_with_rock(0.0).visibility(low, up, 0.0)[0]


def test_refusals_say_plainly_what_the_dem_has_and_what_to_do():
    """Hand-made cases of the pick's refusals: a spot off the DEM's grid is outside the DEM (with its extent),
    not 'hidden'; a spot inside it in a shadow without data says there is no measured ground there, how far
    the nearest is and where, and the way out (move there; --force keeps a given height, so it is named for a
    site_ned_m target only, not for a DOM pixel); a filled hole offers --force."""
    dem = np.full((201, 201), 0.3)  # site N, E in [-2, 2]
    sig = np.full(dem.shape, 0.005)
    with pytest.raises(TargetRefused) as e:
        _pick(_terrain(dem, sig, np.zeros(dem.shape)), 2.5, 0.0)
    msg = e.value.reason
    assert "site N 2.50 E 0.00 is outside the DEM, which covers site N -2.01 to 2.01 and E -2.01 to 2.01 m" in msg
    assert "hidden" not in msg and "did not see" not in msg
    shadow = dem.copy()
    shadow[95:106, 95:106] = np.nan  # a 22-cm square without data around site (0, 0)
    t = _terrain(shadow, sig, np.zeros(dem.shape))
    with pytest.raises(TargetRefused) as e:
        _pick(t, 0.0, 0.0)
    msg = e.value.reason
    assert msg.startswith("the DEM has no height at site N 0.00 E 0.00: the spot is inside the DEM's area but the "
                          "navcams did not see it"), msg
    assert "the DEM has no measured ground within 0.04 m of the spot (13 DEM cells there have no data)" in msg
    assert "0 of the 0" not in msg
    assert "the nearest measured ground is 0.12 m away, at site N -0.12 E 0.00" in msg, msg
    assert msg.endswith("(move the pick to the measured ground at site N -0.12 E 0.00, or run with --force to take "
                        "the DEM's height here anyway)"), msg
    with pytest.raises(TargetRefused) as e:  # a DOM pixel there: --force cannot help (no height to take)
        pick(Target(id="t", dom_px=(100.0, 100.0), range_m=(1.0, 10.0)), None, None, None, t, settings=PickSettings())
    assert "--force" not in e.value.reason and e.value.reason.endswith("(move the pick to the measured ground at "
                                                                       "site N -0.12 E 0.00)"), e.value.reason
    filled = np.zeros(dem.shape)
    filled[90:111, 90:111] = 1
    with pytest.raises(TargetRefused) as e:
        _pick(_terrain(dem, sig, filled), 0.0, 0.0)
    msg = e.value.reason
    assert "too little measured ground around site N 0.00 E 0.00" in msg and "a pick needs 30 % measured" in msg
    assert "the DEM has no measured ground within 0.04 m of the spot (13 cells there have only a height filled in" \
        in msg and "or run with --force" in msg, msg
