"""The run report's pictures: what is drawn where (artists and pixels), nodata never ground-coloured,
window numbers on the previews, the advised drive spot as a pose in the sheet, and every picture explained.

Mini workspaces (read-only references from ``mini_runs``; anything changed is a copy in tmp).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from matplotlib.textpath import TextPath

from pipeline.app.day import open_day, recorded_request
from pipeline.geometry.frames import T_site_rover_from_pose, invert_T, make_T, transform_points
from pipeline.products.artifacts import load_sheet, report_path
from pipeline.products.results import Refusal, SuggestedPose
from pipeline.products.sheet import schema_errors
from pipeline.products.sheet_model import Sheet
from pipeline.tools.simulator.truth import StationTruth
from stages.sheet.grey_raster import NODATA_RGB, NODATA_STRIPE_RGB, grey_rgb
from stages.sheet.mscam_figure import FONT, draw_mscam_figure
from stages.sheet.mscam_view import (
    LABEL_FONT,
    LABEL_OFFSET_PX,
    LABEL_SCALE,
    NUMBER_FONT,
    NUMBER_OFFSET_PX,
    NUMBER_SCALE,
    mscam_preview,
    mscam_render,
    outlined_text,
)
from stages.sheet.report import build_scene, earlier_stations, write_report
from stages.sheet.report_stage import refused_positions
from stages.sheet.site_map import COLORS, draw_site_map


def _day(ws: Path):
    """(context, sheet, scene) of a workspace, as the report stage builds them."""
    from pipeline.products.artifacts import displacement_exists, load_displacement

    ctx = open_day(recorded_request(ws), ws)
    sheet = load_sheet(ctx.ws)
    rec = load_displacement(ctx.ws) if ctx.previous is not None and displacement_exists(ctx.ws) else None
    T = ctx.station.T_site_rover()
    scene = build_scene(sheet, ctx.model, ctx.terrain(), T, ctx.station.info.site_frame, refused_positions(ctx, sheet),
                        ctx.previous.station.id if ctx.previous else None, earlier_stations(ctx.previous, rec, T))
    return ctx, sheet, scene


@pytest.fixture(scope="module")
def day_a(mini_runs):
    return _day(mini_runs["root"] / "A")


@pytest.fixture(scope="module")
def day_b(mini_runs):
    return _day(mini_runs["root"] / "B")


def _artists(fig) -> dict:
    """The map's (or preview's) artists by gid."""
    return {a.get_gid(): a for a in fig.axes[0].get_children() if a.get_gid()}


def _px(fig, e: float, n: float) -> tuple[int, int]:
    """(row, col) in the saved PNG (same dpi) of site (N, E) on the figure's map axes."""
    x, y = fig.axes[0].transData.transform((e, n))
    H = int(round(fig.get_figheight() * fig.dpi))
    return int(round(H - y)), int(round(x))


def _png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, path
    return img[:, :, ::-1].astype(int)  # RGB


def _near(rgb, hexcolor: str, tol: int = 40) -> bool:
    want = np.array([int(hexcolor[i: i + 2], 16) for i in (1, 3, 5)])
    return bool(np.abs(np.asarray(rgb) - want).max() <= tol)


# ------------------------------------------------------------------------------------------ the report of a day
@pytest.mark.parametrize("station", ["A", "B"])
def test_the_report_of_a_mini_day_has_every_picture_each_explained(mini_runs, station):
    md = report_path(mini_runs["root"] / station)
    text = md.read_text()
    sheet = mini_runs[station].sheet
    pics = ["dom_targets.png", "hillshade.png"]
    for c in sheet["commands"]:
        pics += [f"mscam_{c['target_id']}_figure.png", f"mscam_{c['target_id']}.png"]
    for p in pics:
        assert f"({p})" in text and (md.parent / p).is_file(), p
        assert _png(md.parent / p).shape[0] > 400
    assert set(re.findall(r"\]\(([^)]+\.png)\)", text)) == set(pics)  # nothing else, nothing missing
    # what each picture shows is said in words, next to it
    assert "**DOM**" in text and "**Hillshade**" in text and "Pale blue stripes: no data" in text
    assert "north arrow" in text and "scale bar" in text and "window" in text and "3σ" in text
    for r in sheet["refused"]:
        assert f"**{r['target_id']}** [{r['check']}]" in text
    assert f"source: {sheet['rover_pose']['source']}" in text


def test_the_maps_draw_the_rover_every_command_with_its_footprint_and_every_refusal(mini_runs, day_a):
    ctx, sheet, scene = day_a
    T = ctx.station.T_site_rover()
    for layer, name in (("dom", "dom_targets.png"), ("hillshade", "hillshade.png")):
        fig = draw_site_map(scene, ctx.terrain(), layer)
        art = _artists(fig)
        png = _png(report_path(mini_runs["root"] / "A").parent / name)
        # the written picture is the figure at its dpi (to the pixel: matplotlib may round a half pixel down)
        assert np.allclose(png.shape[:2], (fig.get_figheight() * fig.dpi, fig.get_figwidth() * fig.dpi), atol=1.0)
        # the rover at its DEM pose, cyan on the written picture
        (e,), (n,) = art["rover"].get_data()
        assert abs(n - T[0, 3]) < 1e-9 and abs(e - T[1, 3]) < 1e-9
        assert _near(png[_px(fig, e, n)], COLORS["rover"])
        for c in sheet["commands"]:
            p = transform_points(T, np.array(c["target"]["rover_m"]))
            (e,), (n,) = art[f"commanded:{c['target_id']}"].get_data()
            assert np.hypot(n - p[0], e - p[1]) < 1e-9
            poly = art[f"footprint:{c['target_id']}"].get_xy()  # (E, N): the ROI block around the target
            span = np.ptp(poly, axis=0)
            assert 0.05 < span.max() < 3.0 and poly[:, 0].min() - 0.3 < p[1] < poly[:, 0].max() + 0.3
        assert sorted(x["target_id"] for x in sheet["refused"]) == ["soil_far", "soil_hidden"]
        for x in sheet["refused"]:  # every refusal is drawn where it was picked
            pick = next(t for t in ctx.targets if t.id == x["target_id"])
            (e,), (n,) = art[f"refused:{x['target_id']}"].get_data()
            assert (n, e) == pytest.approx(pick.site_ned_m[:2], abs=1e-9)
        r = next(x for x in sheet["refused"] if x["check"] == "science_range")
        pick = next(t for t in ctx.targets if t.id == r["target_id"])  # soil_far, given by site_ned_m
        (e,), (n,) = art[f"refused:{r['target_id']}"].get_data()
        assert (n, e) == pytest.approx(pick.site_ned_m[:2], abs=1e-9)
        assert _near(png[_px(fig, e, n)], COLORS["refused"])
        # the drive spot the aim stage found for it (its line of sight judged against the DEM's sigma) is drawn
        assert [d.target_id for d in scene.drive_spots] == [r["target_id"]] and not scene.no_drive_spot
        assert any(k.startswith(f"drive:{r['target_id']}") for k in art)
        assert "scalebar" in art and "north" in art


def _label_boxes(fig) -> tuple[list, list]:
    """(label Annotations, their text boxes in display px after a draw): every annotation of the map with text."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Annotation, Text

    canvas = fig.canvas if hasattr(fig.canvas, "get_renderer") else FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    labels = [t for t in fig.axes[0].texts if isinstance(t, Annotation) and t.get_text()]
    return labels, [Text.get_window_extent(t, r) for t in labels]  # the text alone, not its leader line


def _overlaps(boxes) -> list[tuple[int, int, float]]:
    out = []
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            a, b = boxes[i], boxes[j]
            w, h = min(a.x1, b.x1) - max(a.x0, b.x0), min(a.y1, b.y1) - max(a.y0, b.y0)
            if w > 0 and h > 0:
                out.append((i, j, float(w * h)))
    return out


@pytest.mark.parametrize("which", ["a", "b", "crowded"])
def test_map_labels_never_overlap_and_moved_ones_have_leader_lines(day_a, day_b, which):
    """The text boxes of the map's labels (after a draw, as matplotlib lays them out) overlap neither each other
    nor any marker; a crowd of targets a few cm apart (as rock_vega / rock_sirius on the sample) gets its labels
    spread out, each moved one tied to its marker by a leader line."""
    import copy

    from matplotlib.transforms import Bbox

    from stages.sheet.site_map import MapTarget

    ctx, _, scene = day_b if which == "b" else day_a
    if which == "crowded":
        scene = copy.deepcopy(scene)
        n0, e0 = next(t.ne_m for t in scene.targets if t.kind == "commanded")
        for k, (dn, de) in enumerate([(0.03, 0.0), (-0.03, 0.02), (0.0, 0.05), (0.06, -0.04), (-0.05, -0.05),
                                      (0.02, 0.08)]):
            scene.targets.append(MapTarget(id=f"rock_crowd_{k}", kind="commanded" if k % 2 else "refused",
                                           ne_m=(n0 + dn, e0 + de), check="pick"))
    for layer in ("dom", "hillshade"):
        fig = draw_site_map(scene, ctx.terrain(), layer)
        labels, boxes = _label_boxes(fig)
        drawn = [t for t in scene.targets if t.ne_m is not None]
        assert len(labels) == len(drawn) + 1 + len(scene.drive_spots) + len(scene.earlier)  # + the rover
        assert _overlaps(boxes) == [], (which, layer, [(labels[i].get_text(), labels[j].get_text(), a)
                                                       for i, j, a in _overlaps(boxes)])
        ax = fig.axes[0]
        k = fig.dpi / 72.0
        for t in labels:
            x, y = ax.transData.transform(t.xy)
            marker = Bbox.from_extents(x - 6 * k, y - 6 * k, x + 6 * k, y + 6 * k)
            assert _overlaps([marker, *boxes]) == [] or all(i != 0 for i, _, _ in _overlaps([marker, *boxes])), \
                (which, t.get_text())
        moved = [t for t in labels if t.arrow_patch is not None]
        for t in labels:  # a label without a leader sits at its marker's corner (8 pt, 6 pt off)
            if t.arrow_patch is None:
                assert tuple(map(abs, t.xyann)) == (8, 6), t.get_text()
        if which == "crowded":
            assert len(moved) >= 3, [t.get_text() for t in moved]


def test_station_bs_map_shows_station_a_and_the_traverse(mini_runs, day_a, day_b):
    """B's maps draw station A (a hollow rover marker, labelled) where B's measured displacement puts it in B's DEM
    frame, and the traverse from it to B's rover; A's own maps draw no earlier station."""
    from pipeline.products.artifacts import load_displacement

    ctx, _, scene = day_b
    assert [s.station for s in scene.earlier] == ["A"] and not day_a[2].earlier
    rec = load_displacement(ctx.ws)
    T_a = ctx.station.T_site_rover() @ invert_T(rec.T_site_rover) @ ctx.previous.T_site_rover  # A in B's DEM frame
    a = scene.earlier[0]
    assert np.hypot(a.ne_m[0] - T_a[0, 3], a.ne_m[1] - T_a[1, 3]) < 1e-9 and rec.passed
    assert a.note == "through the measured displacement"
    # A's telemetry position (the simulator's site frame is shared): the displacement moves it by centimetres
    tel = mini_runs["A"].sheet["rover_pose"]["position_ned_m"]
    assert 0 < np.hypot(a.ne_m[0] - tel[0], a.ne_m[1] - tel[1]) < 0.3
    for layer, name in (("dom", "dom_targets.png"), ("hillshade", "hillshade.png")):
        fig = draw_site_map(scene, ctx.terrain(), layer)
        art = _artists(fig)
        (e,), (n,) = art["station:A"].get_data()
        assert (n, e) == pytest.approx(a.ne_m, abs=1e-9)
        tn, te = art["traverse"].get_ydata(), art["traverse"].get_xdata()
        assert (tn[0], te[0]) == pytest.approx(a.ne_m) and (tn[-1], te[-1]) == pytest.approx(tuple(scene.rover_ne))
        x0, x1 = fig.axes[0].get_xlim()
        y0, y1 = fig.axes[0].get_ylim()
        assert x0 < e < x1 and y0 < n < y1  # the map's extent takes station A in
        assert any(t.get_text() == "station A (earlier)" for t in fig.axes[0].texts)
        png = _png(report_path(mini_runs["root"] / "B").parent / name)  # the day's picture has it too
        r, c = _px(fig, e + 0.5 * (scene.rover_ne[1] - e), n + 0.5 * (scene.rover_ne[0] - n))
        assert any(_near(png[r + dr, c + dc], COLORS["rover"], 60) for dr in range(-2, 3) for dc in range(-2, 3))


def test_a_hand_over_is_drawn_where_the_target_is_on_this_stations_dem(mini_runs, day_b):
    """soil_far, out of range from A, is handed over and (truly visible from B) commanded at B."""
    ctx, sheet, scene = day_b
    fig = draw_site_map(scene, ctx.terrain(), "dom")
    art = _artists(fig)
    (c,) = [c for c in sheet["commands"] if c["flow"] == "cross_station"]
    assert c["target_id"] == "soil_far" and c["target_id"] in ctx.previous.handoff
    m = art[f"handover:{c['target_id']}"]
    assert m.get_color() == COLORS["handover"]
    (e,), (n,) = m.get_data()
    # the truth, in the frame B's DEM was built in (B's telemetry): the displacement carried it there
    tr = StationTruth.of(mini_runs["build"] / "B")
    p_true = np.array(tr.targets["soil_far"]["site_ned_m"])
    want = transform_points(ctx.station.T_site_rover() @ invert_T(tr.T_site_rover), p_true)
    err = np.hypot(n - want[0], e - want[1])
    odometry = np.linalg.norm(ctx.station.T_site_rover()[:2, 3] - tr.T_site_rover[:2, 3])
    print("hand-over drawn", err, "odometry", odometry)
    assert 0 < err < 0.06 < odometry  # not simply the previous pick (that would be off by the odometry error)
    assert any("hand-over from A" in t.get_text() for t in fig.axes[0].texts)
    assert "hand-over" in report_path(mini_runs["root"] / "B").read_text()


def test_a_drive_spot_is_drawn_as_the_sheet_states_it_through_the_sheets_own_frame(mini_runs, day_b, tmp_path):
    """A suggested pose made in B's DEM frame, stated in the sheet's (corrected) frame, drawn back in the DEM's."""
    ctx, sheet, _ = day_b
    T_dem = ctx.station.T_site_rover()
    p = sheet["rover_pose"]
    T_sheet = T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])
    assert np.linalg.norm(T_sheet[:3, 3] - T_dem[:3, 3]) > 0.1  # the frames differ on this day
    # a spot on B's DEM (in the DEM's frame), 2.5 m from the rover, at a bearing where there is DEM data
    bearings = np.deg2rad(np.arange(0, 360, 5))
    ring = T_dem[:2, 3] + 2.5 * np.column_stack([np.cos(bearings), np.sin(bearings)])
    hh = ctx.terrain().height_at(ring[:, 0], ring[:, 1])
    k = int(np.nonzero(np.isfinite(hh))[0][0])
    spot_ne, heading, h = ring[k], 63.0, float(hh[k])
    advice = {"position_ned_m": [*spot_ne, -h], "heading_deg": heading, "drive_m": 2.0, "range_m": 2.5,
              "slope_deg": 3.0, "roughness_m": 0.02}
    pose = SuggestedPose.of_advice(advice, T_dem)
    ws = tmp_path / "B"
    shutil.copytree(mini_runs["root"] / "B", ws)
    rec = Refusal(target_id="soil_far", check="science_range", reason="out of range (test)",
                  advice="drive (test)", suggested_pose=pose).in_frame(T_sheet, T_dem).model_dump(mode="json")
    s2 = sheet.to_json_dict()
    s2["refused"] = [rec]
    assert schema_errors(s2) == []
    s2 = Sheet.model_validate(s2)
    # the sheet's numbers are in its own frame: rover_m = T_sheet^-1 · position
    assert np.allclose(transform_points(invert_T(T_sheet), np.array(rec["suggested_pose"]["position_ned_m"])),
                       rec["suggested_pose"]["rover_m"], atol=1e-9)
    scene = build_scene(s2, ctx.model, ctx.terrain(), T_dem, "site", refused_positions(ctx, s2), "A")
    (d,) = scene.drive_spots
    assert np.allclose(d.ne_m, spot_ne, atol=1e-9) and abs(d.heading_deg - heading) < 0.05
    fig = draw_site_map(scene, ctx.terrain(), "hillshade")
    art = _artists(fig)
    (e,), (n,) = art[f"drive:{rec['target_id']}"].get_data()
    assert (n, e) == pytest.approx(tuple(spot_ne), abs=1e-9)
    md = write_report(ws / "out", ctx.terrain(), s2, ctx.model, T_dem, scene)
    png = _png(md.parent / "hillshade.png")
    assert _near(png[_px(fig, e, n)], COLORS["drive"])
    line = art[f"drive_line:{rec['target_id']}"].get_xydata()  # from the rover to the spot
    assert np.allclose(line, [[T_dem[1, 3], T_dem[0, 3]], [spot_ne[1], spot_ne[0]]])
    assert "drive spot (sheet's site frame)" in md.read_text()


def test_nodata_is_striped_pale_blue_never_a_ground_grey(mini_runs, day_a):
    ctx, _, scene = day_a
    ter = ctx.terrain()
    rng = np.random.default_rng(3)
    drawn = np.array([scene.rover_ne] + [t.ne_m for t in scene.targets if t.ne_m is not None])
    for layer, name, arr in (("dom", "dom_targets.png", ter.dom), ("hillshade", "hillshade.png", ter.dem)):
        fig = draw_site_map(scene, ter, layer)
        png = _png(report_path(mini_runs["root"] / "A").parent / name)
        x0, x1 = fig.axes[0].get_xlim()
        y0, y1 = fig.axes[0].get_ylim()
        g = ter.grid
        for nodata in (True, False):
            # cells well inside nodata (or data) areas, away from the marks, inside the map
            ok = np.isfinite(arr)
            far = cv2.erode((~ok if nodata else ok).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
            ii, jj = np.nonzero(far)
            n, e = g.north0_m + ii * g.cell_m, g.east0_m + jj * g.cell_m
            keep = ((e > x0 + 0.15 * (x1 - x0)) & (e < x1 - 0.25 * (x1 - x0)) & (n > y0 + 0.1 * (y1 - y0))
                    & (n < y1 - 0.25 * (y1 - y0)))
            keep &= np.min(np.hypot(n[:, None] - drawn[:, 0], e[:, None] - drawn[:, 1]), axis=1) > 1.2
            k = rng.choice(np.nonzero(keep)[0], 150, replace=False)
            px = np.array([png[_px(fig, e[i], n[i])] for i in k])
            spread = px.max(axis=1) - px.min(axis=1)  # 0 for a grey
            if nodata:
                # striped, bar the odd sample under a label's text (black or white); never a ground grey
                text = np.all(px < 40, axis=1) | np.all(px > 215, axis=1)
                assert np.mean((px[:, 2] - px[:, 0] > 30) & (spread > 30)) > 0.93, (layer, px[:5])
                assert not np.any((spread <= 6) & ~text), (layer, px[(spread <= 6) & ~text][:5])
            else:
                assert np.mean(spread <= 6) > 0.97, (layer, px[:5])
    # the colours themselves: no grey level, and both stripe tones present
    img = grey_rgb(np.array([[np.nan] * 12, [0.0] * 6 + [1.0] * 6]), period_px=6)
    assert {tuple(v) for v in img[0]} == {NODATA_RGB, NODATA_STRIPE_RGB}
    assert all(len(set(v)) == 1 for v in img[1])


# ------------------------------------------------------------------------------------------ MSCam previews
def test_the_mscam_figure_numbers_every_window_and_draws_block_aim_prediction_and_title(day_a):
    ctx, sheet, _ = day_a
    c = sheet["commands"][0]
    grid = ctx.model.mscam.grid
    img = mscam_render(ctx.model, ctx.terrain(), ctx.station.T_site_rover(), c)
    fig = draw_mscam_figure(ctx.model, c, img)
    art = _artists(fig)
    nums = art["window_numbers"]
    paths, colours = nums.get_paths(), nums.get_facecolors()
    assert len(paths) == grid.n_windows == 64
    size = None
    for k in range(1, grid.n_windows + 1):
        r, col = grid.row_col(k)
        ext = paths[k - 1].get_extents()  # the number sits in its window's top-left corner (MSCam px, v down)
        w = grid.window_px
        assert col * w < ext.x0 < ext.x1 < (col + 0.5) * w and r * w < ext.y0 < ext.y1 < (r + 0.5) * w, k
        # and it is the glyphs of k: the outline of str(k), moved to that corner
        size = size or ext.height
        glyph = TextPath((0, 0), str(k), size=1.0, prop=FONT)
        g = glyph.vertices[glyph.codes != 79] if glyph.codes is not None else glyph.vertices
        v = paths[k - 1].vertices[paths[k - 1].codes != 79] if paths[k - 1].codes is not None else paths[k - 1].vertices
        gs = (g - g.min(axis=0)) / np.ptp(g[:, 1])
        vs = (v - v.min(axis=0)) / np.ptp(v[:, 1])
        assert gs.shape == vs.shape and np.allclose(gs * [1, -1] - (gs * [1, -1]).min(axis=0), vs, atol=1e-6), k
        green = colours[k - 1][1] > 0.8 and colours[k - 1][0] < 0.1
        assert green == (k in c["mscam"]["roi_windows"]), k
    u0, u1, v0, v1 = c["mscam"]["block"]["edges_px"]
    b = art["block"]
    assert (b.get_x(), b.get_y(), b.get_width(), b.get_height()) == (u0, v0, u1 - u0, v1 - v0)
    (au,), (av,) = art["aim"].get_data()
    (pu,), (pv,) = art["predicted"].get_data()
    assert (au, av) == tuple(c["mscam"]["aim_px"]) and (pu, pv) == tuple(c["mscam"]["predicted_target_px"])
    assert art["three_sigma"].width == pytest.approx(2 * c["aiming_error"]["three_sigma_px"][0])
    title = fig.texts[0].get_text()
    assert c["target_id"] in title and f"yaw {c['mast']['yaw_deg']:+.3f}°" in title \
        and f"pitch {c['mast']['pitch_deg']:+.3f}°" in title and f"range {c['range_m']:.2f} m" in title


def _read_number(corner: np.ndarray, bare: np.ndarray, colour) -> int:
    """Which window number (1-64) is drawn on a window's corner (BGR): the one whose drawing onto the bare
    picture gives the closest pixels."""
    def drawn(k):
        a = bare.astype(np.uint8).copy()
        outlined_text(a, str(k), NUMBER_OFFSET_PX, NUMBER_FONT, NUMBER_SCALE, colour)
        return a.astype(int)
    return 1 + int(np.argmin([np.abs(drawn(k) - corner).sum() for k in range(1, 65)]))


def test_the_plain_preview_carries_the_window_numbers(mini_runs, day_a):
    """Every window's corner holds its number (white; green inside the block), on the written file."""
    ctx, sheet, _ = day_a
    grid = ctx.model.mscam.grid
    for c in sheet["commands"]:
        png = cv2.imread(str(report_path(mini_runs["root"] / "A").parent / f"mscam_{c['target_id']}.png")).astype(int)
        img = mscam_render(ctx.model, ctx.terrain(), ctx.station.T_site_rover(), c)
        assert np.array_equal(png, mscam_preview(ctx.model, ctx.terrain(), ctx.station.T_site_rover(), c, render=img))
        bare = cv2.cvtColor(grey_rgb(img, period_px=8), cv2.COLOR_RGB2BGR).astype(int)  # the picture before drawing
        w = grid.window_px // 4
        for k in range(1, grid.n_windows + 1):
            r, col = grid.row_col(k)
            sl = (slice(r * w + 2, r * w + 17), slice(col * w + 2, col * w + 24))
            box, was = png[sl].reshape(-1, 3), bare[sl].reshape(-1, 3)
            lit = np.abs(box - was).max(axis=1) > 60  # the number's glyph and outline
            assert lit.sum() >= 8, (c["target_id"], k)
            # the glyphs are those of k: of all numbers 1-64 drawn at that corner, k's drawing matches best
            corner = (slice(r * w, r * w + 24), slice(col * w, col * w + 30))
            colour = (0, 230, 0) if k in c["mscam"]["roi_windows"] else (255, 255, 255)  # BGR
            assert _read_number(png[corner], bare[corner], colour) == k, (c["target_id"], k)
            bright = box[lit & (box.max(axis=1) > 200)]
            green = np.mean(bright[:, 1] - np.maximum(bright[:, 0], bright[:, 2]) > 100)  # BGR
            assert len(bright) >= 3 and (green > 0.7 if k in c["mscam"]["roi_windows"] else green == 0), \
                (c["target_id"], k, green)
        # elsewhere in the window (below the number) the picture is the render, untouched
        assert np.array_equal(png[w // 2: w - 2, w // 2: w - 2], bare[w // 2: w - 2, w // 2: w - 2])


def test_the_plain_preview_names_its_target_once_with_a_hugging_outline(mini_runs, day_a):
    """The target's name (bottom left, yellow) is drawn once, its black outline within 2 px of the glyphs on
    either side: a second, thicker copy of the text drifted right by about a pixel per glyph ("rock_rigell")."""
    ctx, sheet, _ = day_a
    for c in sheet["commands"]:
        png = cv2.imread(str(report_path(mini_runs["root"] / "A").parent / f"mscam_{c['target_id']}.png")).astype(int)
        img = mscam_render(ctx.model, ctx.terrain(), ctx.station.T_site_rover(), c)
        bare = cv2.cvtColor(grey_rgb(img, period_px=8), cv2.COLOR_RGB2BGR).astype(int)
        (w, h), _ = cv2.getTextSize(c["target_id"], LABEL_FONT, LABEL_SCALE, 1)
        y = png.shape[0] - LABEL_OFFSET_PX[1]
        sl = (slice(y - h - 6, y + 8), slice(0, LABEL_OFFSET_PX[0] + w + 40))
        box, was = png[sl], bare[sl]
        yellow = (box[..., 2] > 170) & (box[..., 1] > 170) & (box[..., 0] < 110)  # BGR
        dark = (box.max(axis=2) < 60) & (np.abs(box - was).max(axis=2) > 30)
        cy, cd = np.nonzero(yellow.any(axis=0))[0], np.nonzero(dark.any(axis=0))[0]
        assert yellow.sum() > 5 * len(c["target_id"]) and len(cd), c["target_id"]
        assert 0 <= cy[0] - cd[0] <= 2 and 0 <= cd[-1] - cy[-1] <= 2, (c["target_id"], cy[[0, -1]], cd[[0, -1]])
        assert abs(cy[0] - LABEL_OFFSET_PX[0]) <= 2 and abs(cy[-1] - (LABEL_OFFSET_PX[0] + w)) <= 3, c["target_id"]


# ------------------------------------------------------------------------------------------ the advised pose
def test_a_suggested_pose_is_restated_in_another_site_frame_exactly():
    rng = np.random.default_rng(7)
    from scipy.spatial.transform import Rotation

    T_was = T_site_rover_from_pose([1.0, -2.0, -0.3], 40.0, 3.0, -2.0)
    dyaw = 2.5
    T_fix = make_T(Rotation.from_euler("z", dyaw, degrees=True).as_matrix(), rng.normal(size=3) * 0.3)
    T_new = T_fix @ T_was  # the same rover in a site frame turned by dyaw about down and shifted
    s = {"position_ned_m": [4.0, 1.5, -0.1], "heading_deg": 170.0, "drive_m": 5.7, "range_m": 3.0, "slope_deg": 4.0,
         "roughness_m": 0.05}
    a = SuggestedPose.of_advice(s, T_was)
    b = a.in_frame(T_new, T_was)
    assert np.allclose(b.position_ned_m, transform_points(T_fix, np.array(s["position_ned_m"])), atol=1e-12)
    assert b.rover_m == a.rover_m and abs(((b.heading_deg - 170.0 - dyaw) + 180) % 360 - 180) < 1e-9
    same = a.in_frame(T_was, T_was)
    assert np.allclose(same.position_ned_m, a.position_ned_m, atol=1e-12) and abs(same.heading_deg - a.heading_deg) < 1e-9
    r = Refusal(target_id="t", check="science_range", reason="far", suggested_pose=a)
    assert r.in_frame(T_new, T_was).suggested_pose == b and Refusal(target_id="t", check="pick", reason="x").in_frame(
        T_new, T_was).suggested_pose is None


@pytest.mark.parametrize("field,value", [("range_m", 0.0), ("slope_deg", 95.0), ("drive_m", -1.0),
                                         ("position_ned_m", [1.0, 2.0]), ("heading_deg", 720.0), ("extra", 1)])
def test_the_schema_bounds_the_suggested_pose(mini_runs, field, value):
    sheet = mini_runs["A"].sheet.to_json_dict()
    r = next(r for r in sheet["refused"] if r["check"] == "science_range")
    r["suggested_pose"] = {"position_ned_m": [1.0, 2.0, 0.1], "heading_deg": 10.0, "rover_m": [0.5, 0.2, 3.0],
                           "drive_m": 3.0, "range_m": 2.5, "slope_deg": 4.0, "roughness_m": 0.03}
    assert schema_errors(sheet) == []
    r["suggested_pose"][field] = value
    assert schema_errors(sheet)


def test_the_days_drive_spot_is_in_the_sheet_and_on_the_maps(mini_runs):
    """Station A's out-of-range target: the advice's pose in the sheet, in the sheet's frame, drawn on both maps."""
    sheet = mini_runs["A"].sheet
    r = next(r for r in sheet["refused"] if r["check"] == "science_range")
    s = r["suggested_pose"]
    n, e = (float(x) for x in re.search(r"site N (-?[0-9.]+) E (-?[0-9.]+)", r["advice"]).groups())
    assert abs(s["position_ned_m"][0] - n) < 0.006 and abs(s["position_ned_m"][1] - e) < 0.006
    p = sheet["rover_pose"]
    T = T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])
    assert np.allclose(transform_points(invert_T(T), np.array(s["position_ned_m"])), s["rover_m"], atol=1e-6)
    assert 0 < s["drive_m"] < 15 and 1.5 <= s["range_m"] <= 6.0
    ctx, sheet, scene = _day(mini_runs["root"] / "A")
    md = report_path(mini_runs["root"] / "A")
    for layer, name in (("dom", "dom_targets.png"), ("hillshade", "hillshade.png")):
        fig = draw_site_map(scene, ctx.terrain(), layer)
        (x,), (y,) = _artists(fig)[f"drive:{r['target_id']}"].get_data()
        assert (y, x) == pytest.approx((n, e), abs=0.006)
        assert _near(_png(md.parent / name)[_px(fig, x, y)], COLORS["drive"])
    assert f"drive spot for {r['target_id']}" in " ".join(t.get_text() for t in fig.axes[0].texts)


def test_the_pictures_drawn_on_two_processes_are_the_bytes_drawn_in_one(mini_runs, day_a, tmp_path):
    ctx, sheet, scene = day_a
    assert sheet["commands"]
    out = {}
    for w in (1, 2):
        md = write_report(tmp_path / f"w{w}", ctx.terrain(), sheet, ctx.model, ctx.station.T_site_rover(), scene,
                          workers=w)
        out[w] = {p.name: p.read_bytes() for p in sorted(md.parent.iterdir())}
    assert out[1].keys() == out[2].keys() and len(out[1]) == 3 + 2 * len(sheet["commands"])
    assert out[1] == out[2]


def test_the_box_grid_finds_every_overlap_a_test_of_every_box_finds():
    """The grid of placed label boxes (the map's near-linear label placement) answers as a test against every box
    would: boxes of many sizes, some spanning many cells, some only touching (no overlap)."""
    from stages.sheet.site_map import _BoxGrid

    rng = np.random.default_rng(7)
    lo = rng.uniform(-200, 800, (600, 2))
    boxes = np.column_stack([lo, lo + rng.uniform(1, 150, (600, 2))])
    g = _BoxGrid(cell_px=48.0)
    for b in boxes[:100]:
        g.add(b)
    b0 = boxes[0]
    queries = boxes[100:].tolist() + [b0.tolist(), [b0[2], b0[1], b0[2] + 5, b0[3]], [b0[0], b0[3], b0[2], b0[3] + 9]]
    answers = []
    for q in queries:
        want = any(min(q[2], b[2]) > max(q[0], b[0]) and min(q[3], b[3]) > max(q[1], b[1]) for b in boxes[:100])
        assert g.hits(np.array(q)) == want, q
        answers.append(want)
    assert 50 < sum(answers) < len(answers) - 50  # both answers tested, many times


def test_a_map_of_hundreds_of_targets_labels_those_it_has_room_for_and_no_label_overlaps(day_a):
    """200 targets in a 5 m fan: every marker drawn, labels never overlapping one another or a marker; the ones
    with no room left off, counted in the legend (before: every label placed, over others when it had to)."""
    import copy

    from stages.sheet.site_map import MapTarget

    ctx, _, scene = day_a
    scene = copy.deepcopy(scene)
    rng = np.random.default_rng(31)
    rn, re_ = scene.rover_ne
    h = np.deg2rad(scene.rover_heading_deg)
    r, th = rng.uniform(1.5, 6.0, 200), rng.uniform(-1.0, 1.0, 200)
    for k in range(200):
        scene.targets.append(MapTarget(id=f"crowd_{k:03d}", kind="commanded",
                                       ne_m=(rn + r[k] * np.cos(h + th[k]), re_ + r[k] * np.sin(h + th[k]))))
    fig = draw_site_map(scene, ctx.terrain(), "dom")
    art = _artists(fig)
    assert all(f"commanded:crowd_{k:03d}" in art for k in range(200))
    labels, boxes = _label_boxes(fig)
    assert _overlaps(boxes) == []
    ax = fig.axes[0]
    k = fig.dpi / 72.0
    from matplotlib.transforms import Bbox

    markers = [Bbox.from_extents(*(ax.transData.transform(t.ne_m[::-1]) - 6 * k),
                                 *(ax.transData.transform(t.ne_m[::-1]) + 6 * k)) for t in scene.targets if t.ne_m]
    assert all(i >= len(markers) or j < len(markers) for i, j, _ in _overlaps(markers + boxes)), "a label on a marker"
    n_all = len([t for t in scene.targets if t.ne_m is not None]) + 1 + len(scene.drive_spots) + len(scene.earlier)
    assert 30 <= len(labels) < n_all and len(labels) + len(fig.unlabelled) == n_all
    legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert f"{len(fig.unlabelled)} of {n_all} labels left off for want of room" in legend
    # with no room for all, the rover, the drive spots and the refusals are labelled first (the commands after)
    texts = {t.get_text() for t in labels}
    assert f"rover at {scene.station}" in texts and scene.drive_spots
    assert all(any(t.startswith(f"drive spot for {d.target_id}") for t in texts) for d in scene.drive_spots)
    assert all(any(x.startswith(f"{t.id}\nrefused") for x in texts) for t in scene.targets if t.kind == "refused")


def test_a_report_of_more_commands_than_it_previews_names_the_others(mini_runs, day_a, tmp_path):
    ctx, sheet, scene = day_a
    ids = [c["target_id"] for c in sheet["commands"]]
    assert len(ids) >= 2
    md = write_report(tmp_path, ctx.terrain(), sheet, ctx.model, ctx.station.T_site_rover(), scene, workers=1,
                      max_previews=1)
    text = md.read_text()
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(
        ["dom_targets.png", "hillshade.png", f"mscam_{ids[0]}_figure.png", f"mscam_{ids[0]}.png"])
    assert set(re.findall(r"\]\(([^)]+\.png)\)", text)) == {"dom_targets.png", "hillshade.png",
                                                         f"mscam_{ids[0]}_figure.png", f"mscam_{ids[0]}.png"}
    assert f"### The other {len(ids) - 1} commands (no preview drawn here)" in text
    assert text.rstrip().endswith(", ".join(ids[1:]) + ".") and "POST /api/preview" in text
    for tid in ids:  # every command still in the table
        assert f"| {tid} |" in text
