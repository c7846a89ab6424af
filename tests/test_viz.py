"""labelprop.viz: PNG / PLY writers and the bird's-eye and range-image rasterisers."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from labelprop.viz import (
    bar_chart, bev_image, colorize, draw_text, range_image, read_ply, read_png, stack_images, text_mask, write_ply, write_png,
)


def test_png_round_trip_and_structure(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (17, 23, 3), dtype=np.uint8)
    write_png(tmp_path / "a.png", img)
    data = (tmp_path / "a.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and data.endswith(b"IEND\xaeB`\x82")
    # Each chunk's CRC is right (what image viewers check).
    pos = 8
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        body = data[pos + 4:pos + 8 + n]
        assert int.from_bytes(data[pos + 8 + n:pos + 12 + n], "big") == zlib.crc32(body)
        pos += 12 + n
    np.testing.assert_array_equal(read_png(tmp_path / "a.png"), img)
    write_png(tmp_path / "g.png", img[:, :, 0])  # grey is expanded to RGB
    np.testing.assert_array_equal(read_png(tmp_path / "g.png")[:, :, 2], img[:, :, 0])
    with pytest.raises(ValueError):
        write_png(tmp_path / "bad.png", np.zeros((2, 2, 4), np.uint8))


def test_colorize_uses_the_palette_and_marks_unknown_ids():
    pal = np.array([[1, 2, 3], [4, 5, 6]], np.uint8)
    out = colorize(np.array([1, 0, -1, 7]), pal, unknown=(9, 9, 9))
    assert out.tolist() == [[4, 5, 6], [1, 2, 3], [9, 9, 9], [9, 9, 9]]


def test_bev_places_points_and_the_highest_wins():
    pts = np.array([[0.05, 0.05, 0.0], [0.05, 0.05, 2.0], [0.95, -0.95, 0.0], [5, 5, 0]], np.float64)
    cols = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]], np.uint8)
    img = bev_image(pts, cols, extent=(-1, 1, -1, 1), resolution=0.1, background=(7, 7, 7))
    assert img.shape == (20, 20, 3)
    assert img[9, 9].tolist() == [0, 255, 0]  # +x up, +y left; the higher point drawn last
    assert img[0, 19].tolist() == [0, 0, 255]  # front-right corner
    assert (img == 7).all(axis=2).sum() == 400 - 2  # the out-of-extent point is dropped


def test_range_image_projects_and_the_nearest_wins():
    pts = np.array([[10, 0, 0], [5, 0, 0], [0, 10, 0], [-10, 0, -1.0]], np.float64)
    cols = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3], [4, 4, 4]], np.uint8)
    img = range_image(pts, cols, width=360, height=28, fov_up=3, fov_down=-25)
    row0 = 3  # elevation 0 is 3 deg below the top at 1 deg per row
    assert img[row0, 180].tolist() == [2, 2, 2]  # front (azimuth 0) in the middle, nearest point
    assert img[row0, 90].tolist() == [3, 3, 3]  # left (+90 deg) a quarter in
    assert (img[:, 0] == 4).all(axis=1).any() or (img[:, 359] == 4).all(axis=1).any()  # behind at the edges
    rows = range_image(pts[:2], cols[:2], width=8, height=4, rows=np.array([2, 3]))
    assert rows[2, 4].tolist() == [1, 1, 1] and rows[3, 4].tolist() == [2, 2, 2]
    front = range_image(pts[:2], cols[:2], width=60, height=20, fov_up=10, fov_down=-10, h_fov=(30, -30))
    assert front[10, 30].tolist() == [2, 2, 2]


def test_stack_images_pads_to_the_widest():
    out = stack_images([np.zeros((2, 3, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)], gap=1)
    assert out.shape == (7, 5, 3) and out[0, 4].tolist() == [255, 255, 255]


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path, binary):
    rng = np.random.default_rng(1)
    pts = rng.standard_normal((50, 3)).astype(np.float32)
    cols = rng.integers(0, 256, (50, 3), dtype=np.uint8)
    write_ply(tmp_path / "c.ply", pts, cols, binary=binary)
    text = (tmp_path / "c.ply").read_bytes()
    assert text.startswith(b"ply\nformat ") and b"element vertex 50" in text
    p2, c2 = read_ply(tmp_path / "c.ply")
    np.testing.assert_allclose(p2, pts, atol=0 if binary else 1e-5)
    np.testing.assert_array_equal(c2, cols)
    write_ply(tmp_path / "n.ply", pts, binary=binary)
    p3, c3 = read_ply(tmp_path / "n.ply")
    assert c3 is None and len(p3) == 50
    with pytest.raises(ValueError):
        write_ply(tmp_path / "x.ply", pts, cols[:3])


def test_text_is_drawn_with_the_font_and_clipped():
    one = text_mask("1", scale=1)
    assert one.shape == (7, 6) and one[:, 2].all() and not one[:, 5].any()  # the stem, then 1 px spacing
    assert text_mask("ab", 2).shape == (14, 24) and np.array_equal(text_mask("ab"), text_mask("AB"))
    img = np.zeros((10, 10, 3), np.uint8)
    draw_text(img, "888", 5, 5, (255, 0, 0))  # mostly outside: clipped, no error
    assert img[5:, 5:, 0].any() and not img[:5].any() and not img[:, :5].any()


def test_bar_chart_bar_heights_follow_the_values():
    colors = np.array([[200, 0, 0], [0, 0, 200]], np.uint8)
    values = np.array([[10.0, 40.0], [20.0, np.nan]])
    img = bar_chart(["a", "b"], ["s1", "s2"], values, colors, y_max=40.0, plot_height=200)
    red = np.all(img == colors[0], axis=2)[:, 68:].sum(axis=0)  # per column; the legend swatches end at x=67
    blue = np.all(img == colors[1], axis=2)[:, 68:].sum(axis=0)
    # 10 and 40 of 40 over 200 px; 20 of 40; the NaN draws no bar; every bar is 19 px wide
    assert sorted(set(red[red > 0].tolist())) == [50, 200] and (red > 0).sum() == 2 * 19
    assert set(blue[blue > 0].tolist()) == {100} and (blue > 0).sum() == 19


def test_bar_chart_reference_line_at_its_value():
    colors = np.array([[0, 0, 200]], np.uint8)
    img = bar_chart(["a", "b"], ["s"], np.array([[10.0, 30.0]]), colors, y_max=40.0, plot_height=200,
                    lines=[(20.0, "goal")])
    line_rgb = np.array([200, 30, 30], np.uint8)
    rows = np.flatnonzero(np.all(img == line_rgb, axis=2).sum(axis=1) > img.shape[1] // 2)
    axis = int(np.flatnonzero((img[:, 60] == 0).all(axis=1)).max())  # the x axis: the lowest black row at x=60
    # a 2-px line halfway up the 200-px plot (20 of 40), drawn over the bars
    assert len(rows) == 2 and axis - rows.max() in (99, 100, 101)
